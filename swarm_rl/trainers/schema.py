"""The training config's schema as a user reads it: every field, its value and its meaning.

``swarm-rl train --schema [overrides]`` prints, for each ``section.field``, the value the run
would get (the dataclass default, the task's YAML, then the overrides) and the meaning,
which is the comment written beside or above the field in :mod:`swarm_rl.trainers.fields`
(one source: the comments there are the documentation).
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import io
import textwrap
import tokenize

from omegaconf import DictConfig, OmegaConf

from swarm_rl.trainers import fields as config_module


def _comments(source: str) -> dict[int, str]:
    """Line number -> the comment text on that line."""
    out = {}
    for token in tokenize.generate_tokens(io.StringIO(source).readline):
        if token.type == tokenize.COMMENT:
            out[token.start[0]] = token.string.lstrip("#").strip()
    return out


def field_meanings() -> dict[str, dict[str, str]]:
    """Dataclass name -> field -> its comment (the one on its line, else the block above)."""
    source = inspect.getsource(config_module)
    comments, lines = _comments(source), source.splitlines()
    out: dict[str, dict[str, str]] = {}
    for node in ast.parse(source).body:
        if not isinstance(node, ast.ClassDef):
            continue
        fields = {}
        for item in node.body:
            if not (isinstance(item, ast.AnnAssign) and isinstance(item.target, ast.Name)):
                continue
            line = item.lineno
            if line in comments and not lines[line - 1].lstrip().startswith("#"):
                text = comments[line]
            else:
                above, row = [], line - 1
                while row in comments and lines[row - 1].lstrip().startswith("#"):
                    above.insert(0, comments[row])
                    row -= 1
                text = " ".join(above)
            fields[item.target.id] = text
        out[node.name] = fields
    return out


def schema_rows(cfg: DictConfig) -> list[tuple[str, str, str]]:
    """``(key, value, meaning)`` of every field of ``cfg`` (a loaded training config)."""
    meanings = field_meanings()
    rows = []

    def walk(cls, prefix: str) -> None:
        for f in dataclasses.fields(cls):
            key = f"{prefix}{f.name}"
            section = getattr(config_module, f.type, None) if isinstance(f.type, str) else f.type
            if dataclasses.is_dataclass(section):
                walk(section, f"{key}.")
                continue
            value = OmegaConf.select(cfg, key)
            shown = OmegaConf.to_container(value) if OmegaConf.is_config(value) else value
            rows.append((key, repr(shown), meanings.get(cls.__name__, {}).get(f.name, "")))

    walk(config_module.TrainConfig, "")
    return rows


def format_schema(cfg: DictConfig, width: int = 100) -> str:
    """The rows of :func:`schema_rows`, a key and its value a line, the meaning below."""
    rows = schema_rows(cfg)
    key_width = max(len(key) for key, _, _ in rows)
    indent = " " * (key_width + 2)
    out = []
    for key, value, meaning in rows:
        out.append(f"{key:<{key_width}}  {value}")
        if meaning:
            out.extend(textwrap.wrap(meaning, width, initial_indent=indent, subsequent_indent=indent))
    return "\n".join(out)
