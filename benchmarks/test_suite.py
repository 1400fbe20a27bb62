"""The test suite of two checkouts, back to back: wall time, pytest's summary and line coverage.

    python benchmarks/test_suite.py --old REV --json docs/results/benchmarks/test_suite.json

Checks out ``REV`` and this repository's committed HEAD into temporary git worktrees and
runs ``python -m pytest -q --cov=swarm_rl`` in each with this interpreter (its installed
packages; the checkout first on ``PYTHONPATH``), one after the other, the new one first.
Prints and writes each run's wall time, the load average before it, pytest's summary line
and coverage.py's TOTAL line (statements, missed, percent), and the new wall time over the
old one (``ratio``). Run it on an idle machine: the suite uses every core.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import results_file

ROOT = Path(__file__).resolve().parents[1]
TOTAL = re.compile(r"^TOTAL\s+(\d+)\s+(\d+)\s+(\d+)%", re.M)
SUMMARY = re.compile(r"^=* ?(\d+ passed.*?) ?=*$", re.M)


def run(checkout: Path) -> dict:
    """One pytest run with coverage in ``checkout``."""
    env = {**os.environ, "PYTHONPATH": str(checkout)}
    load = os.getloadavg()[0]
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--cov=swarm_rl",
                           "--cov-report=term"], cwd=checkout, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - start
    total, summary = TOTAL.search(done.stdout), SUMMARY.findall(done.stdout)
    if total is None:
        raise SystemExit(f"no coverage TOTAL line from the run in {checkout} (exit {done.returncode}):\n"
                         + done.stdout[-2000:])
    statements, missed, percent = map(int, total.groups())
    return {"returncode": done.returncode, "wall_s": wall, "load_before": load, "summary": summary[-1] if summary else "",
            "statements": statements, "missed": missed, "coverage_pct": percent}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--old", required=True, help="the git revision to compare with")
    parser.add_argument("--json", help="also write the rows, machine and load to this JSON file")
    args = parser.parse_args()
    about = results_file.machine()
    revisions = {"new": "HEAD", "old": args.old}
    rows = []
    with tempfile.TemporaryDirectory(prefix="swarm-rl-tests-") as tmp:
        for entry, rev in revisions.items():
            checkout = Path(tmp) / entry
            subprocess.run(["git", "worktree", "add", "--detach", "-q", str(checkout), rev], cwd=ROOT, check=True)
            try:
                commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=checkout, check=True,
                                        capture_output=True, text=True).stdout.strip()
                row = {"entry": entry, "commit": commit, **run(checkout)}
            finally:
                subprocess.run(["git", "worktree", "remove", "--force", str(checkout)], cwd=ROOT, check=True)
            rows.append(row)
            print(f"{entry} ({commit}): exit {row['returncode']}, {row['wall_s']:.0f} s (load before "
                  f"{row['load_before']:.1f}); {row['summary']}; coverage {row['coverage_pct']}% "
                  f"({row['missed']} of {row['statements']} lines missed)", flush=True)
    ratio = rows[0]["wall_s"] / rows[1]["wall_s"]
    print(f"new / old wall time: {ratio:.2f}")
    results_file.write(args.json, rows, about, ratio=ratio)


if __name__ == "__main__":
    main()
