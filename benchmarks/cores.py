"""Cores: wall time of two swarm-rl commands with 1 and with W workers, back to back.

    python benchmarks/cores.py                      # both commands, W = 2
    python benchmarks/cores.py --workers 4 --only train

``evaluate``: the README's table of the learned rendezvous policies (docs/guide.md, paper
metric tables) with ``--workers 1`` and ``--workers W``; ``train``: a short default
training (``train.iterations=100 eval.final_agents=[10]``) with ``collector.workers=1``
and ``collector.workers=W``. Each command runs in its own process from this checkout; the
table gives wall and CPU seconds (the children's user + system time), their ratio to the
one-worker run and the load average before each run (the machine's other work counts).
Target of issue 14 (not a test): ratio <= 0.60 for both on 2 cores.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
POLICIES = ("centralized,circumcenter,checkpoints/rendezvous_n25.pt,checkpoints/rendezvous_n25_nohold.pt,"
            "checkpoints/rendezvous_n25_disc.pt,checkpoints/rendezvous_n0.pt")


def command(name: str, workers: int, out: Path) -> list[str]:
    cli = [sys.executable, "-m", "swarm_rl.cli"]
    if name == "evaluate":
        return [*cli, "evaluate", "--task", "rendezvous", "--policies", POLICIES, "--agents", "10,20,50,100",
                "--trials", "25", "--seed", "1000", "--out", str(out), "--workers", str(workers), "--no-progress"]
    return [*cli, "train", "train.iterations=100", "eval.final_agents=[10]", f"collector.workers={workers}",
            f"logger.out_dir={out}", "--no-progress"]


def timed(argv: list[str]) -> tuple[float, float]:
    """Wall and CPU seconds of one command (CPU: its process tree's user + system time)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(argv, cwd=ROOT, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--only", choices=["evaluate", "train"])
    args = parser.parse_args()
    print("| command | workers | wall s | CPU s | wall ratio | load before |")
    print("|---|---:|---:|---:|---:|---:|")
    with tempfile.TemporaryDirectory(prefix="swarm-rl-cores-") as tmp:
        for name in [args.only] if args.only else ["evaluate", "train"]:
            base = None
            for workers in (1, args.workers):
                load = os.getloadavg()[0]
                wall, cpu = timed(command(name, workers, Path(tmp) / f"{name}_w{workers}"))
                base = base or wall
                print(f"| {name} | {workers} | {wall:.1f} | {cpu:.1f} | {wall / base:.2f} | {load:.1f} |", flush=True)


if __name__ == "__main__":
    main()
