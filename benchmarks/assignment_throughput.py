"""Labelled particle assignment: the warm-started expert against the cold one, side by side.

Agent-steps per second of ``ParticleAssignmentEnv`` with random actions through
``step_and_maybe_reset`` (one torch thread, each run in a fresh process, as in
``env_throughput.py``), for three experts in one run: no labels, the cold exact solver
(one full bottleneck solve per swarm and step, the expert before its warm start), and the
warm-started exact solver (:mod:`swarm_rl.core.assignment_warm`, the env's expert).

    python benchmarks/assignment_throughput.py                 # K = 100, B = 32 and K = 1000, B = 1
    python benchmarks/assignment_throughput.py --points 100x32 --seconds 5 --json out.json

``--malloc system`` runs them with the C library's allocator instead of the CLI's
(:mod:`swarm_rl.allocator`), for a side-by-side ratio.
"""

from __future__ import annotations

import argparse
import os
import time

import results_file
from env_throughput import measure


def _points(text: str) -> list[tuple[int, int]]:
    try:
        return [tuple(int(v) for v in point.split("x")) for point in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"--points must look like 100x32,1000x1, got {text!r}") from None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--points", type=_points, default=[(100, 32), (1000, 1)], help="KxB,KxB,...")
    parser.add_argument("--seconds", type=float, default=5.0, help="timed duration per run (at least 5 steps)")
    parser.add_argument("--malloc", choices=["keep", "system"], default="keep",
                        help="keep: the CLI's allocator settings (swarm_rl.allocator); system: the C library's own")
    parser.add_argument("--json", help="also write the rows, machine and load to this JSON file")
    args = parser.parse_args()
    about, rows = results_file.machine(), []

    print(f"machine: {about['cpu']}, {about['cores']} cores, python {about['python']}, 1 torch thread, "
          f"load average {about['load_start']:.1f} at start")
    print("| K | B | expert | agent-steps/s | ms/step | warm / cold |")
    print("|---:|---:|---|---:|---:|---:|")
    start = time.time()
    for k, b in args.points:
        def run(labels: bool, **options) -> dict:
            return measure("particle_assignment", k, b, labels, args.seconds, layout="dense", malloc=args.malloc,
                           **options)

        runs = {"none (no labels)": run(False), "cold exact": run(True, cold_expert=True), "warm exact": run(True)}
        cold = runs["cold exact"]["agent_steps_per_s"]
        for name, r in runs.items():
            ratio = f"{r['agent_steps_per_s'] / cold:.1f}x" if name == "warm exact" else ""
            print(f"| {k} | {b} | {name} | {r['agent_steps_per_s']:,.0f} | {r['ms_per_step']:.2f} | {ratio} |",
                  flush=True)
            rows.append({"K": k, "B": b, "expert": name, "malloc": args.malloc, **r,
                         "warm_over_cold": r["agent_steps_per_s"] / cold if name == "warm exact" else None,
                         "over_unlabelled": r["cpu_ms_per_step"] / runs["none (no labels)"]["cpu_ms_per_step"]})
    print(f"wall time {time.time() - start:.0f} s, load average {os.getloadavg()[0]:.1f} at the end")
    results_file.write(args.json, rows, about, seconds=args.seconds)


if __name__ == "__main__":
    main()
