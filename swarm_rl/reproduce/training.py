"""Training of the communication-size sweep's policies (``configs/sweep_rendezvous.yaml``).

Each member (message size n, training seed s) is one ``swarm_rl.trainers.dagger.train`` run;
its small policy file goes to ``checkpoints/sweep/rendezvous_n{n}_seed{s}.pt``, where
``reproduce`` looks for it before training a missing one.
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

from omegaconf import OmegaConf

from swarm_rl.trainers.config import CONFIG_DIR, load_config

SWEEP_CONFIG = CONFIG_DIR / "sweep_rendezvous.yaml"
SWEEP_DIR = Path(__file__).resolve().parents[2] / "checkpoints" / "sweep"


def member_path(comm_size: int, seed: int, folder: Path = SWEEP_DIR) -> Path:
    return Path(folder) / f"rendezvous_n{comm_size}_seed{seed}.pt"


def sweep_config(*, comm_size: int, seed: int, iterations: int | None = None, out_dir: str | Path):
    """The validated sweep config of one member; ``iterations`` overrides the YAML budget."""
    overrides = [f"comm_size={comm_size}", f"seed={seed}", f"logger.out_dir={out_dir}"]
    if iterations is not None:
        overrides.append(f"train.iterations={iterations}")
    return load_config(overrides, base=OmegaConf.load(SWEEP_CONFIG))


def train_member(*, comm_size: int, seed: int, path: str | Path, iterations: int | None = None,
                 progress: bool = False) -> Path:
    """Train one sweep member and write its policy file to ``path``."""
    from swarm_rl.trainers.dagger import train

    with tempfile.TemporaryDirectory(prefix="swarm-rl-sweep-") as run_dir:
        cfg = sweep_config(comm_size=comm_size, seed=seed, iterations=iterations, out_dir=run_dir)
        train(cfg, progress=progress)
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(Path(run_dir) / "policy.pt", path)
    return Path(path)


if __name__ == "__main__":  # python -m swarm_rl.reproduce.training N SEED [N SEED ...]
    import sys
    import time

    import torch

    torch.set_num_threads(1)
    args = [int(a) for a in sys.argv[1:]]
    for n, s in zip(args[::2], args[1::2]):
        target = member_path(n, s)
        if target.exists():
            print(f"skip {target}", flush=True)
            continue
        t0 = time.perf_counter()
        train_member(comm_size=n, seed=s, path=target)
        print(f"trained n={n} seed={s} in {time.perf_counter() - t0:.0f} s -> {target}", flush=True)
