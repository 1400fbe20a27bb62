"""Training of the communication-size sweep's policies (``configs/sweeps/comm_size.yaml``).

Each member (message size n, training seed s) is one run of that sweep (``swarm-rl sweep``'s
machinery, local backend): a ``swarm-rl train`` run of ``configs/sweep_rendezvous.yaml`` in
``RUNS/n{n}_seed{s}/``, resumable; its small policy file is copied to
``checkpoints/sweep/rendezvous_n{n}_seed{s}.pt``, where ``reproduce`` looks for it before
training a missing one, and the finished run's training checkpoint is deleted (its replay
buffer makes it 46 MB; the run folder keeps ``done.json``, ``policy.pt`` and ``eval/``).
"""

from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path

from swarm_rl.sweep import Sweep, expand, load_sweep, run_sweep
from swarm_rl.tasks.base import CONFIG_DIR

COMM_SWEEP = CONFIG_DIR / "sweeps" / "comm_size.yaml"
SWEEP_DIR = Path(__file__).resolve().parents[2] / "checkpoints" / "sweep"


def member_path(comm_size: int, seed: int, folder: Path = SWEEP_DIR) -> Path:
    return Path(folder) / f"rendezvous_n{comm_size}_seed{seed}.pt"


def member_sweep(*, seeds, sizes, iterations: int | None = None) -> Sweep:
    """``configs/sweeps/comm_size.yaml`` over these seeds and sizes; ``iterations``
    overrides the base config's budget."""
    sweep = load_sweep(COMM_SWEEP)
    overrides = (*sweep.overrides, f"train.iterations={iterations}") if iterations is not None else sweep.overrides
    return replace(sweep, axes={"seed": list(seeds), "comm_size": list(sizes)}, overrides=overrides)


def train_members(targets: dict[tuple[int, int], Path], *, runs_dir: Path, iterations: int | None = None,
                  jobs: int = 1, log=print) -> None:
    """Train the members ``(n, seed) -> policy file`` in ``runs_dir`` (finished runs are kept,
    interrupted ones resume) and copy each run's ``policy.pt`` to its file."""
    sweep = member_sweep(seeds=sorted({s for _, s in targets}), sizes=sorted({n for n, _ in targets}),
                         iterations=iterations)
    runs = [r for r in expand(sweep, runs_dir) if (r.values["comm_size"], r.values["seed"]) in targets]
    result = run_sweep(runs, runs_dir, backend="local", jobs=jobs, log=log)
    if result["errors"]:
        name, error = next(iter(result["errors"].items()))
        raise ValueError(f"communication sweep: run {name} failed: {error} (see {Path(runs_dir) / name / 'train.log'})")
    for run in runs:
        path = targets[run.values["comm_size"], run.values["seed"]]
        path.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(run.out_dir / "policy.pt", path)
        (run.out_dir / "checkpoint.pt").unlink(missing_ok=True)  # 46 MB with its buffer; done.json marks the run
