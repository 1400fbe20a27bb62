"""The JSON file a benchmark writes with ``--json PATH``: its rows, and the machine and load
they were measured on, for docs/render.py to render into docs/benchmarks.md."""

from __future__ import annotations

import json
import os
import platform
from pathlib import Path


def machine() -> dict:
    """The CPU, its core count, Python and torch, and the 1-minute load average now."""
    import torch

    from swarm_rl.numerics import cpu_model

    return {"cpu": cpu_model(), "cores": os.cpu_count(), "python": platform.python_version(),
            "torch": torch.__version__, "load_start": round(os.getloadavg()[0], 2)}


def write(path: str | Path | None, rows: list[dict], about: dict, **extra) -> None:
    """Write ``rows`` with ``about`` (from :func:`machine`, with the load at the end added) and
    ``extra`` fields to ``path``; nothing when ``path`` is ``None``."""
    if path is None:
        return
    about = {**about, "load_end": round(os.getloadavg()[0], 2)}
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as f:
        json.dump({"machine": about, **extra, "rows": rows}, f, indent=1, default=float)
    print(f"wrote {path}")
