"""Import a script of ``examples/`` or ``benchmarks/`` as a module (neither is a package)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


def load_example(name: str):
    """``examples/<name>.py`` as a module."""
    return _load(EXAMPLES / f"{name}.py")


def load_benchmark(name: str):
    """``benchmarks/<name>.py`` as a module (a benchmark puts its own folder on ``sys.path``
    for its helpers, e.g. ``results_file``)."""
    return _load(ROOT / "benchmarks" / f"{name}.py")


def _load(path: Path):
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
