"""One run of a sweep, in whatever process executes it (a pool process or a Ray worker).

A run folder is a normal ``swarm-rl train`` folder plus two small files:
``run.json`` (written when an attempt starts: the run's config, attempt count, host and
process id) and ``done.json`` (the completion marker, written after the final checkpoint,
evaluation and ``policy.pt``: the learned policy's final table). A run with ``done.json``
is skipped; one with a ``checkpoint.pt`` but no marker continues from it (``resume=True``,
exact at batch boundaries); a folder that another config made is refused.
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import sys
import time
from pathlib import Path

from omegaconf import OmegaConf

from swarm_rl.sweep.spec import OWNED, Run
from swarm_rl.trainers.fields import TrainConfig

RUN_FILE, DONE_FILE = "run.json", "done.json"


def _with_defaults(config: dict, defaults: dict) -> dict:
    """``config`` with the fields it lacks taken from ``defaults`` (nested sections too)."""
    filled = {**defaults, **config}
    for key, value in defaults.items():
        if isinstance(value, dict) and isinstance(config.get(key), dict):
            filled[key] = _with_defaults(config[key], value)
    return filled


def _comparable(config: dict) -> dict:
    """A run's config without its folder (a sweep's folder may move), a field added to the
    schema after the run started taking its default (what that run ran with)."""
    config = _with_defaults(config, OmegaConf.to_container(OmegaConf.structured(TrainConfig)))
    logger = {k: v for k, v in config.get("logger", {}).items() if k != OWNED.split(".")[1]}
    return {**config, "logger": logger}


def _difference(a: dict, b: dict, prefix: str = "") -> tuple[str, object, object]:
    """The first field (dotted) in which two configs differ, and its two values."""
    for key in sorted(a.keys() | b.keys()):
        x, y = a.get(key), b.get(key)
        if isinstance(x, dict) and isinstance(y, dict) and x != y:
            return _difference(x, y, f"{prefix}{key}.")
        if x != y:
            return f"{prefix}{key}", x, y
    return prefix.rstrip(".") or "?", a, b


def _read(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as error:
        raise ValueError(f"sweep run file {str(path)!r} cannot be read ({error}); delete it to redo the run") from None


def state(run: Run) -> str:
    """``"done"``, ``"resume"`` (a checkpoint, no marker) or ``"new"``; a ValueError when the
    folder holds a run of another config."""
    started = _read(run.out_dir / RUN_FILE)
    if started is not None and _comparable(started.get("config", {})) != _comparable(run.config):
        name, mine, theirs = _difference(_comparable(run.config), _comparable(started.get("config", {})))
        raise ValueError(f"run folder {str(run.out_dir)!r} holds a run of another config ({name}: {mine!r} here, "
                         f"{theirs!r} there); use another --out or delete the folder")
    if (run.out_dir / DONE_FILE).is_file():
        return "done"
    return "resume" if (run.out_dir / "checkpoint.pt").is_file() else "new"


def record(run: Run) -> dict:
    """The completion marker of a finished run."""
    return _read(run.out_dir / DONE_FILE)


@contextlib.contextmanager
def _output_to(path: Path):
    """This process's stdout and stderr (file descriptors 1 and 2, so the output of loggers
    and libraries too) appended to ``path``, restored afterwards."""
    sys.stdout.flush(), sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    with open(path, "a") as log:
        os.dup2(log.fileno(), 1), os.dup2(log.fileno(), 2)
        try:
            yield
        finally:
            sys.stdout.flush(), sys.stderr.flush()
            os.dup2(saved[0], 1), os.dup2(saved[1], 2)
            os.close(saved[0]), os.close(saved[1])


def _write(path: Path, data: dict) -> None:
    """JSON written to a temporary file, then renamed: a killed run leaves no half marker."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    os.replace(tmp, path)


def _learned(rows: list[dict]) -> list[dict]:
    keep = ("num_agents", "trials", "convergence_rate", "mean_time")
    return [{k: r[k] for k in keep} for r in rows if r["policy"] == "learned"]


def train_run(run: Run) -> dict:
    """Skip, resume or start ``run`` exactly as ``swarm-rl train`` (output in the folder's
    ``train.log``); returns its completion marker."""
    from swarm_rl import allocator, numerics

    numerics.pin()  # before this process's first torch kernel, as the CLI does
    allocator.keep_freed_memory()
    now = state(run)
    if now == "done":
        return record(run)
    from swarm_rl.io import checkpoint as ckpt
    from swarm_rl.trainers import train
    from swarm_rl.trainers.config import load_config

    started = _read(run.out_dir / RUN_FILE) or {}
    attempt = started.get("attempt", 0) + 1
    run.out_dir.mkdir(parents=True, exist_ok=True)
    ckpt_path = run.out_dir / "checkpoint.pt"
    resumed_from = ckpt.load(ckpt_path).get("iteration") if now == "resume" else None
    _write(run.out_dir / RUN_FILE, {
        "name": run.name, "overrides": list(run.overrides), "attempt": attempt, "host": socket.gethostname(),
        "pid": os.getpid(), "resumed_from": resumed_from, "config": run.config})
    t0 = time.perf_counter()
    with _output_to(run.out_dir / "train.log"):
        result = train(load_config(list(run.overrides), base=run.base), resume=now == "resume", progress=False)
    done = {"name": run.name, "values": run.values, "overrides": list(run.overrides), "attempt": attempt,
            "resumed_from": resumed_from, "wall_s": round(time.perf_counter() - t0, 2), "host": socket.gethostname(),
            "table": str(run.out_dir / "eval" / "results.csv"), "policy": str(run.out_dir / "policy.pt"),
            "learned": _learned(result["rows"])}
    _write(run.out_dir / DONE_FILE, done)
    return done
