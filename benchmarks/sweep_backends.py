"""Wall time of one small sweep (``sweep_backends.yaml``: 4 runs) on each backend, back to
back on this machine: ``--backend local --jobs 1``, ``--jobs 2`` and ``--backend ray``
(a Ray started on this machine). Each is the ``swarm-rl sweep`` command in a fresh
process into its own folder, timed from start to exit (imports, process or Ray start-up
and the summary included); the runs' own times come from each ``summary.csv``. The point
of the Ray row is that the same command runs on a cluster; on one machine it can only
match the local pool.

    python benchmarks/sweep_backends.py --out /tmp/sweep_bench
"""

from __future__ import annotations

import argparse
import csv
import os
import subprocess
import sys
import time
from pathlib import Path

CONFIG = Path(__file__).with_name("sweep_backends.yaml")
BACKENDS = {"local --jobs 1": ["--jobs", "1"], "local --jobs 2": ["--jobs", "2"], "ray": ["--backend", "ray"]}


def timed_sweep(out: Path, flags: list[str]) -> dict:
    command = [sys.executable, "-m", "swarm_rl.cli", "sweep", str(CONFIG), "--out", str(out), *flags]
    t0 = time.perf_counter()
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    with open(out / "summary.csv") as f:
        runs = [float(r["wall_s"]) for r in csv.DictReader(f) if r["status"] == "done"]
    return {"wall_s": wall, "runs": len(runs), "run_s_sum": sum(runs), "run_s_max": max(runs)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, required=True, help="folder of the three sweeps (must not hold them yet)")
    args = parser.parse_args()
    rows = {}
    for label, flags in BACKENDS.items():
        load = os.getloadavg()[0]
        rows[label] = {**timed_sweep(args.out / label.replace(" ", "_").replace("-", ""), flags), "load": load}
        print(f"{label}: {rows[label]['wall_s']:.0f} s", flush=True)
    base = rows["local --jobs 1"]["wall_s"]
    print("| backend | runs | sweep wall s | speed-up vs --jobs 1 | sum of run times s | longest run s | load before |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for label, r in rows.items():
        print(f"| {label} | {r['runs']} | {r['wall_s']:.0f} | {base / r['wall_s']:.2f}x | {r['run_s_sum']:.0f} | "
              f"{r['run_s_max']:.0f} | {r['load']:.1f} |")


if __name__ == "__main__":
    main()
