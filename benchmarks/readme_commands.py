"""The README's two command lines in a fresh clone, timed, as a new user runs them.

    python benchmarks/readme_commands.py --json docs/results/timings/readme_commands.json
    python benchmarks/readme_commands.py --lines test        # only the test line (with --json, the
                                                             # file keeps the train line's entry)

Clones this repository's committed HEAD into a temporary folder, runs each ``python3 -m venv
...`` line of README.md there with bash (the first trains, the second installs the test
extras and runs the tests), and prints and writes each line's exit status, wall time and
the load average before it; for the test line also pytest's summary line. Run it on an idle
machine: the times are the README's.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from train_speedup import machine  # noqa: E402  (the same machine line)


def readme_lines(readme: Path) -> list[str]:
    """The README's setup-and-run lines: ``bash`` blocks' lines that start a venv."""
    blocks = re.findall(r"```bash\n(.*?)```", readme.read_text(), flags=re.S)
    return [line for block in blocks for line in block.splitlines() if line.startswith("python3 -m venv")]


def run_line(line: str, cwd: Path) -> dict:
    load = os.getloadavg()[0]
    start = time.perf_counter()
    done = subprocess.run(["bash", "-c", line], cwd=cwd, capture_output=True, text=True,
                          env={**os.environ, "MPLBACKEND": "Agg"})
    wall = time.perf_counter() - start
    tail = [text for text in done.stdout.splitlines() if re.search(r"\d+ passed", text)]
    failed = [text for text in done.stdout.splitlines() if text.startswith(("FAILED", "ERROR"))]
    return {"command": line, "returncode": done.returncode, "wall_s": wall, "load_before": load,
            "summary": tail[-1].strip("= ") if tail else None,
            **({"failed": failed, "output_tail": (done.stdout + done.stderr).splitlines()[-40:]}
               if done.returncode else {})}


def phase_times(runs: Path) -> list[dict]:
    """Where a training's time went: per phase (a curriculum's ``phase<i>`` folders first,
    then the run's own), its batches and the seconds spent waiting for collection and
    updating, summed from the run's ``time/collect_s`` and ``time/update_s`` scalars."""
    out = []
    for scalars in sorted(runs.glob("*/**/train/scalars/time"), key=lambda s: (len(s.parts), str(s)), reverse=True):
        per_batch = {}  # one "batch,seconds" row per batch
        for name in ("collect_s", "update_s"):
            with open(scalars / f"{name}.csv") as f:
                per_batch[name] = [float(row.split(",")[1]) for row in f if row.strip()]
        out.append({"phase": str(scalars.parents[2].relative_to(runs)), "batches": len(per_batch["update_s"]),
                    **{name: sum(values) for name, values in per_batch.items()}})
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lines", choices=["both", "train", "test"], default="both")
    parser.add_argument("--json", type=Path, help="also write the figures here (docs/render.py reads them)")
    parser.add_argument("--keep-runs", type=Path, metavar="DIR",
                        help="copy each clone's runs/ folder (what the train line trained) into DIR/<line>")
    args = parser.parse_args(argv)
    lines = readme_lines(ROOT / "README.md")
    if len(lines) != 2:
        raise SystemExit(f"README.md: expected 2 command lines, found {len(lines)}")
    chosen = {"both": lines, "train": lines[:1], "test": lines[1:]}[args.lines]
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, line in zip(("train", "test") if args.lines == "both" else (args.lines,), chosen):
            clone = Path(tmp) / name
            subprocess.run(["git", "clone", "-q", str(ROOT), str(clone)], check=True)
            results[name] = run_line(line, clone)
            runs = clone / "runs"  # what the train line trained
            if runs.is_dir():
                results[name]["phases"] = phase_times(runs)
                if args.keep_runs:
                    shutil.copytree(runs, args.keep_runs / name, dirs_exist_ok=True)
            r = results[name]
            print(f"{name}: exit {r['returncode']}, {r['wall_s']:.0f} s (load before {r['load_before']:.2f})"
                  + (f"; {r['summary']}" if r["summary"] else ""))
            for phase in r.get("phases", []):
                print(f"  {phase['phase']}: {phase['batches']} batches, {phase['update_s']:.0f} s updating, "
                      f"{phase['collect_s']:.0f} s waiting for collection")
            for text in r.get("failed") or r.get("output_tail", [])[-5:]:
                print("  " + text)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        about = machine()
        commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], check=True,
                                capture_output=True, text=True).stdout.strip()
        for r in results.values():
            r["commit"] = commit
        kept = {}  # one line rerun: the other line's entry stays, if measured on this machine
        if args.lines != "both" and args.json.is_file():
            old = json.loads(args.json.read_text())
            if old.get("machine") == about:
                kept = {name: old[name] for name in ("train", "test") if name in old and name not in results}
        args.json.write_text(json.dumps({"machine": about, **kept, **results}, indent=2) + "\n")
    return 0 if all(r["returncode"] == 0 for r in results.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
