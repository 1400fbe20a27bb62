"""Soak: a long DAgger run at a small size, its resident memory every ``--every`` batches.

The default rendezvous config (replay buffer, checkpoints every 50 batches, evaluation)
at K = 5 with 4 swarms and 12-step batches, so that 10,000 batches take minutes; the
buffer (8,000 segments, 8 a batch) is full from batch 1,000 on, so RSS after batch 1,000
and after the last batch compare a steady state. Writes a JSON record and prints a table.

    python benchmarks/soak.py                          # 10,000 batches
    python benchmarks/soak.py --batches 2000 --every 250
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from pathlib import Path

import torch

from swarm_rl import allocator, numerics
from swarm_rl.trainers.config import load_config
from swarm_rl.trainers.dagger import train


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batches", type=int, default=10_000)
    parser.add_argument("--every", type=int, default=500, help="record RSS every this many batches")
    parser.add_argument("--out", type=Path, default=Path("outputs/soak.json"))
    args = parser.parse_args()
    numerics.pin()
    allocator.keep_freed_memory()  # as the CLI does
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as run_dir:
        cfg = load_config([
            "env.num_agents=5", "env.num_envs=4", "collector.steps_per_batch=12",
            f"train.iterations={args.batches}", "eval.interval=1000", "eval.agents=[5]", "eval.trials=4",
            "eval.final_agents=[5]", "eval.final_trials=4", "eval.baselines=[]", "logger.backend=csv",
            f"logger.out_dir={run_dir}",
        ])
        start = time.perf_counter()
        history = train(cfg, progress=False)["history"]
        wall = time.perf_counter() - start
    marks = [1, *range(args.every, args.batches + 1, args.every)]
    rss = {b: history[b - 1]["system/rss_mib"] for b in marks}
    reference = rss.get(1000, rss[marks[1]])
    record = {
        "batches": args.batches, "wall_s": round(wall, 1), "rss_mib": rss,
        "growth_after_1000": rss[marks[-1]] / reference - 1.0,
        "machine": {"cpu": numerics.cpu_model(), "python": platform.python_version(), "torch": torch.__version__},
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(record, indent=2) + "\n")
    print("| batch | RSS MiB |\n|---:|---:|")
    for b in marks:
        print(f"| {b} | {rss[b]:.1f} |")
    print(f"\n{args.batches} batches in {wall:.0f} s; RSS after the last batch is "
          f"{100 * record['growth_after_1000']:+.1f}% of RSS after batch 1000; wrote {args.out}")


if __name__ == "__main__":
    main()
