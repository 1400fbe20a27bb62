"""The default training of two checkouts, back to back: wall time, its ratio, final tables.

    python benchmarks/train_speedup.py --old ../swarm-rl-old          # old first, then this checkout
    python benchmarks/train_speedup.py --old ../old --overrides seed=1

Each checkout runs ``swarm-rl train`` with its own default config (``PYTHONPATH`` set to the
checkout, one process tree at a time, so the two never share the cores) and writes its run
folder under ``--out``. The table gives each run's wall time (the command from start to its
final table), CPU time (user + system of the process and its children), the load average
before it, and the ratio of the new wall time to the old one; then both final tables'
learned rows (convergence rate and mean time at every K) side by side.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def machine() -> str:
    """The CPU model and the cores this process may use."""
    from swarm_rl.numerics import cpu_model

    return f"{cpu_model()}, {len(os.sched_getaffinity(0))} cores"


def run(checkout: Path, out: Path, overrides: list[str]) -> dict:
    env = {**os.environ, "PYTHONPATH": str(checkout)}
    argv = [sys.executable, "-m", "swarm_rl.cli", "train", "--no-progress", f"logger.out_dir={out}", *overrides]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    load = os.getloadavg()[0]
    start = time.perf_counter()
    subprocess.run(argv, env=env, cwd=checkout, check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    with open(out / "eval" / "results.csv") as f:
        rows = [r for r in csv.DictReader(f) if r["policy"] == "learned"]
    return {"wall": wall, "cpu": cpu, "load": load, "rows": {int(r["num_agents"]): r for r in rows}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--old", type=Path, required=True, help="a checkout of the version to compare against")
    parser.add_argument("--new", type=Path, default=ROOT, help="the new checkout (default: this one)")
    parser.add_argument("--out", type=Path, default=Path("runs/train_speedup"), help="run folders (old/, new/)")
    parser.add_argument("--overrides", nargs="*", default=[], metavar="KEY=VALUE", help="for both runs")
    parser.add_argument("--json", type=Path, help="also write the figures here (docs/render.py reads them)")
    args = parser.parse_args()
    results = {name: run(path.resolve(), (args.out / name).resolve(), args.overrides)
               for name, path in (("old", args.old), ("new", args.new))}
    old, new = results["old"], results["new"]
    print("| run | wall s | CPU s | load before |\n|---|---:|---:|---:|")
    for name, r in results.items():
        print(f"| {name} | {r['wall']:.0f} | {r['cpu']:.0f} | {r['load']:.2f} |")
    print(f"\nnew / old wall time: {new['wall'] / old['wall']:.3f} (speed-up {old['wall'] / new['wall']:.2f}x)\n")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({
            "machine": machine(), "overrides": args.overrides, "ratio": new["wall"] / old["wall"],
            **{name: {"wall_s": r["wall"], "cpu_s": r["cpu"], "load_before": r["load"],
                      "learned": {str(k): {"convergence_rate": float(v["convergence_rate"]),
                                           "mean_time": float(v["mean_time"])} for k, v in r["rows"].items()}}
               for name, r in results.items()}}, indent=2) + "\n")
    print("| K | old CR % | old mean t | new CR % | new mean t |\n|---:|---:|---:|---:|---:|")
    for k in sorted(old["rows"]):
        o, n = old["rows"][k], new["rows"].get(k, {})
        print(f"| {k} | {float(o['convergence_rate']):.0f} | {float(o['mean_time']):.1f} | "
              f"{float(n.get('convergence_rate', 'nan')):.0f} | {float(n.get('mean_time', 'nan')):.1f} |")


if __name__ == "__main__":
    main()
