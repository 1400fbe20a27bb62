"""Cores: what a second core buys the two commands that use it, back to back.

    python benchmarks/cores.py                      # both commands
    python benchmarks/cores.py --only train --batches 100

``train``: the default training's first phase for ``--batches`` batches, three ways: one process
(``collector.prefetch=false``, the in-process collector), the default (``prefetch`` with
one collection worker: collection and update at once on two cores) and ``prefetch`` with
two collection workers. Its throughput is batches per second of training (the run's own
``time/collect_s + time/update_s``, without the start and the final table), and the ratio
is each setup's throughput over the one-process run's (``ratio`` in the JSON file). ``evaluate``: the README's table
of the learned rendezvous policies with ``--workers 1`` and ``--workers W`` (wall ratio;
``ratio`` in the JSON file is the speed-up, W = 1's wall time over W's).
Each command runs in its own process from this checkout; the table also gives the CPU
seconds (the children's user + system time) and the load average before each run (the
machine's other work counts).
"""

from __future__ import annotations

import argparse
import csv
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import results_file

ROOT = Path(__file__).resolve().parents[1]
POLICIES = "centralized,circumcenter,checkpoints/rendezvous_n25.pt,checkpoints/rendezvous_n0.pt"  # one observation
TRAIN_SETUPS = {  # label -> overrides
    "one process": ["collector.prefetch=false", "collector.workers=1"],
    "prefetch, 1 worker (default)": ["collector.prefetch=true", "collector.workers=1"],
    "prefetch, 2 workers": ["collector.prefetch=true", "collector.workers=2"],
}


def timed(argv: list[str]) -> tuple[float, float]:
    """Wall and CPU seconds of one command (CPU: its process tree's user + system time)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(argv, cwd=ROOT, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def training_seconds(out: Path) -> float:
    """Collect + update seconds of every batch of a run (its CSV logs)."""
    total = 0.0
    for name in ("collect_s", "update_s"):
        with open(out / "train" / "scalars" / "time" / f"{name}.csv") as f:
            total += sum(float(row[1]) for row in csv.reader(f))
    return total


def train(batches: int, tmp: Path) -> list[dict]:
    cli = [sys.executable, "-m", "swarm_rl.cli", "train", "--no-progress", f"train.iterations={batches}",
           "curriculum=[]", "eval.final_agents=[10]", "eval.baselines=[]", "eval.interval=0"]  # the first phase
    print("| train setup | batches | wall s | CPU s | batches / s | throughput ratio | load before |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    base, rows = None, []
    for i, (label, overrides) in enumerate(TRAIN_SETUPS.items()):
        out = tmp / f"train{i}"
        load = os.getloadavg()[0]
        wall, cpu = timed([*cli, *overrides, f"logger.out_dir={out}"])
        rate = batches / training_seconds(out)
        base = base or rate
        print(f"| {label} | {batches} | {wall:.1f} | {cpu:.1f} | {rate:.2f} | {rate / base:.2f} | {load:.1f} |",
              flush=True)
        rows.append({"command": "train", "setup": label, "batches": batches, "wall_s": wall, "cpu_s": cpu,
                     "batches_per_s": rate, "ratio": rate / base, "load_before": load})
    return rows


def evaluate(workers: int, tmp: Path) -> list[dict]:
    cli = [sys.executable, "-m", "swarm_rl.cli", "evaluate", "--task", "rendezvous", "--policies", POLICIES,
           "--agents", "10,20,50,100", "--trials", "25", "--seed", "1000", "--no-progress"]
    print("| command | workers | wall s | CPU s | wall ratio | load before |\n|---|---:|---:|---:|---:|---:|")
    base, rows = None, []
    for w in (1, workers):
        load = os.getloadavg()[0]
        wall, cpu = timed([*cli, "--workers", str(w), "--out", str(tmp / f"evaluate_w{w}")])
        base = base or wall
        print(f"| evaluate | {w} | {wall:.1f} | {cpu:.1f} | {wall / base:.2f} | {load:.1f} |", flush=True)
        rows.append({"command": "evaluate", "setup": f"{w} worker(s)", "workers": w, "wall_s": wall, "cpu_s": cpu,
                     "ratio": base / wall, "load_before": load})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--workers", type=int, default=2, help="evaluate's second worker count (default 2)")
    parser.add_argument("--batches", type=int, default=60, help="training batches per setup (default 60)")
    parser.add_argument("--only", choices=["evaluate", "train"])
    parser.add_argument("--json", help="also write the rows, machine and load to this JSON file")
    args = parser.parse_args()
    about, rows = results_file.machine(), []
    with tempfile.TemporaryDirectory(prefix="swarm-rl-cores-") as tmp:
        if args.only in (None, "train"):
            rows += train(args.batches, Path(tmp))
        if args.only in (None, "evaluate"):
            rows += evaluate(args.workers, Path(tmp))
    results_file.write(args.json, rows, about)


if __name__ == "__main__":
    main()
