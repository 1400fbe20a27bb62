"""``NAME=VALUE`` options from the command line (``--env``, ``--fault``), parsed once."""

from __future__ import annotations

import ast
from collections.abc import Iterable


def parse_pairs(pairs: Iterable[str], *, allowed: set[str], flag: str, what: str, numbers_only: bool = False) -> dict:
    """``["eps=0.5", "horizon=300"]`` -> ``{"eps": 0.5, "horizon": 300}``.

    Values are Python literals (a non-literal stays a string unless ``numbers_only``);
    a name outside ``allowed`` is a ValueError naming it, ``what`` says what it would be.
    """
    options = {}
    for pair in pairs:
        name, sep, text = pair.partition("=")
        if not sep:
            raise ValueError(f"{flag} expects NAME=VALUE, got {pair!r}")
        if name not in allowed:
            raise ValueError(f"unknown {what} {name!r}; allowed: {', '.join(sorted(allowed))}")
        try:
            options[name] = ast.literal_eval(text)
        except (ValueError, SyntaxError):
            if numbers_only:
                raise ValueError(f"{what} {name} needs a number, got {text!r}") from None
            options[name] = text
    return options
