"""Rendezvous from every start family: the policy alone, and what a wrapper has to change.

Evaluates the given policies (laws, checkpoints, ``shield:NAME`` ...) from each start family
of :data:`swarm_rl.envs.starts.START_FAMILIES` and ``mixed`` at the given sizes, most likely
action, and writes one ``results.csv`` / ``results.json`` whose rows are ``evaluate``'s
with a ``start`` field, then prints a table per K: CR % / mean t_RV, and beside each learned
row its time over the expert's and the links of the start it broke.

    python benchmarks/start_families.py --policies centralized,checkpoints/rendezvous_n25.pt \\
        --agents 50,100 --trials 20 --out docs/results/start_families

The targets of a policy alone (CR >= 95% from every family at K = 50 and 100 within 1.3x
the expert's mean time) are checked by ``--check``, which exits 1 listing each miss.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path

import torch

from swarm_rl.envs.starts import START_FAMILIES
from swarm_rl.evaluation import evaluate
from swarm_rl.evaluation.evaluate import COLUMNS

FAMILIES = (*START_FAMILIES, "mixed")
CR_MIN, RATIO_MAX = 95.0, 1.3


def run(policies: list[str], agents: list[int], trials: int, seed: int, horizon: int, workers) -> list[dict]:
    rows = []
    for family in FAMILIES:
        for row in evaluate(task="rendezvous", policies=policies, agents=agents, trials=trials, seed=seed,
                            env_kwargs={"start": family, "horizon": horizon}, workers=workers, progress=False):
            rows.append({"start": family, **row})
        print(f"{family}: done", file=sys.stderr)
    return rows


def cell(rows: list[dict], policy: str, family: str, k: int) -> dict:
    return next(r for r in rows if r["policy"] == policy and r["start"] == family and r["num_agents"] == k)


def table(rows: list[dict], k: int, expert: str = "centralized") -> str:
    policies = list(dict.fromkeys(r["policy"] for r in rows))
    lines = [f"K = {k} | " + " | ".join(FAMILIES), "|".join(["---"] * (len(FAMILIES) + 1))]
    for policy in policies:
        cells = []
        for family in FAMILIES:
            r = cell(rows, policy, family, k)
            text = f"{r['convergence_rate']:.0f} / {r['mean_time']:.1f}"
            if policy != expert and any(p == expert for p in policies):
                ratio = r["mean_time"] / cell(rows, expert, family, k)["mean_time"]
                text += f" ({ratio:.2f}x, {r['lost_start_links']} lost)"
            cells.append(text)
        lines.append(f"{policy} | " + " | ".join(cells))
    return "\n".join(f"| {line} |" for line in lines)


def misses(rows: list[dict], policy: str, expert: str = "centralized") -> list[str]:
    out = []
    for r in (r for r in rows if r["policy"] == policy):
        ratio = r["mean_time"] / cell(rows, expert, r["start"], r["num_agents"])["mean_time"]
        if not (r["convergence_rate"] >= CR_MIN and ratio <= RATIO_MAX):
            out.append(f"{r['start']} K = {r['num_agents']}: CR {r['convergence_rate']:.0f}%, {ratio:.2f}x the expert")
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policies", default="centralized,checkpoints/rendezvous_n25.pt")
    parser.add_argument("--agents", default="50,100")
    parser.add_argument("--trials", type=int, default=20)
    parser.add_argument("--seed", type=int, default=777, help="evaluation seed (training uses others)")
    parser.add_argument("--horizon", type=int, default=600)
    parser.add_argument("--workers", default="auto")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--check", metavar="POLICY", help="exit 1 unless POLICY meets the targets everywhere")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    policies = [p for p in args.policies.split(",") if p]
    agents = [int(k) for k in args.agents.split(",")]
    workers = args.workers if args.workers == "auto" else int(args.workers)
    rows = run(policies, agents, args.trials, args.seed, args.horizon, workers)
    args.out.mkdir(parents=True, exist_ok=True)
    with open(args.out / "results.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=["start", *COLUMNS])
        writer.writeheader()
        writer.writerows({c: row.get(c, math.nan) for c in ["start", *COLUMNS]} for row in rows)
    (args.out / "results.json").write_text(json.dumps(rows, indent=2, allow_nan=True) + "\n")
    for k in agents:
        print(table(rows, k) + "\n")
    if args.check:
        failed = misses(rows, args.check)
        print("\n".join(failed) if failed else f"{args.check}: every target met")
        return 1 if failed else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
