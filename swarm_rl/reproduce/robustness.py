"""Robustness to faults: convergence rate and t_RV against each fault's level for
the centralized expert, the circumcenter law and the learned policies, and per fault whether
the learned policy degrades more or less gracefully than the circumcenter law."""

from __future__ import annotations

import time
from pathlib import Path

from swarm_rl.evaluation.policies import resolve_policy
from swarm_rl.evaluation.robustness import FAILURE_STEP, LABELS, LEVELS, compare, fault_sweep, plot_fault_sweep
from swarm_rl.reproduce.common import QUICK_HORIZON, LabelledPolicies, Settings, fmt_cell
from swarm_rl.reproduce.stats import with_intervals

NAME = "robustness"
TITLE = "Robustness to faults"
POLICIES = ["centralized", "circumcenter", "learned_n25", "learned_n0"]
FULL = {"num_agents": 20, "trials": 25}
QUICK = {"num_agents": 6, "trials": 2}
QUICK_LEVELS = {fault: (levels[0], levels[-1]) for fault, levels in LEVELS.items()}


def run(out_dir: Path, settings: Settings) -> dict:
    t0 = time.perf_counter()
    size = QUICK if settings.quick else FULL
    paths = {"centralized": "centralized", "circumcenter": "circumcenter",
             **{label: settings.checkpoints[label] for label in POLICIES[2:]}}

    def factory(label, env, channel=None):
        return resolve_policy(str(paths[label]), env, channel=channel)

    levels = QUICK_LEVELS if settings.quick else LEVELS
    observe = LabelledPolicies(paths).observation()  # the blocks the files read
    if settings.quick:
        observe["horizon"] = QUICK_HORIZON
    rows = fault_sweep(policies=POLICIES, **size, seed=settings.seed, levels=levels, make_policy=factory,
                       progress=settings.progress, env_kwargs=observe)
    rows = [with_intervals(r) for r in rows]
    figure = plot_fault_sweep(rows, Path(out_dir) / NAME / "robustness.png")
    verdicts = compare(rows, "learned_n25") + compare(rows, "learned_n0")
    return {"title": TITLE, "rows": rows, "verdicts": verdicts, "policies": POLICIES, "seed": settings.seed,
            **size, "failure_step": FAILURE_STEP, "levels": {f: list(v) for f, v in levels.items()},
            "figures": [str(figure.relative_to(out_dir))], "wall_s": time.perf_counter() - t0}


def _table(rows: list[dict], fault: str, policies: list[str]) -> str:
    cells = [r for r in rows if r["fault"] == fault]
    lines = [f"| {LABELS[fault]} | " + " | ".join(policies) + " |", "|---:|" + "---|" * len(policies)]
    for level in dict.fromkeys(r["level"] for r in cells):
        by_policy = {r["policy"]: r for r in cells if r["level"] == level}
        lines.append(f"| {level:g} | " + " | ".join(fmt_cell(by_policy[p]) for p in policies) + " |")
    return "\n".join(lines)


def markdown(data: dict) -> str:
    out = [
        f"Rendezvous, K = {data['num_agents']}, {data['trials']} trials per point, evaluation seed {data['seed']}: "
        "every policy meets the same initial states and the same fault draws. Each fault is swept alone. "
        f"Failed agents fail at step {data['failure_step']}, stop, go silent and are excluded from the goal "
        "condition (the diameter of the working agents must fall within eps). The centralized expert acts on "
        "the global state, so only failures affect it. Cells: CR [95% Wilson] / mean t_RV of successful "
        "trials [95% t-interval].",
        "",
        f"![robustness]({data['figures'][0]})",
        "",
        "| fault | learned | CR at none -> worst level (learned) | circumcenter | verdict vs circumcenter |",
        "|---|---|---|---|---|",
    ]
    for v in data["verdicts"]:
        out.append(
            f"| {v['fault']} (worst {v['learned_worst_level']:g}) | {v['learned']} | "
            f"{v['learned_cr_first']:.0f}% -> {v['learned_cr_last']:.0f}%, time x{v['learned_time_ratio']:.2f} | "
            f"{v['baseline_cr_first']:.0f}% -> {v['baseline_cr_last']:.0f}%, time x{v['baseline_time_ratio']:.2f} | "
            f"degrades {v['verdict']} circumcenter |"
        )
    out.append("")
    out.append("The circumcenter law and the expert send no messages, so message dropout and noise cannot affect "
               "them; for those two faults the comparison only says how much the learned policy loses.")
    out.append("Graceful = the smaller drop of convergence rate from no fault to the worst level; within 2 points, "
               "the smaller growth of mean t_RV decides (within 0.05 of each other: about as gracefully).")
    for fault in data["levels"]:
        out += ["", f"**{LABELS[fault]}**", "", _table(data["rows"], fault, data["policies"])]
    return "\n".join(out) + "\n"


def claims(data: dict) -> list[dict]:
    by_fault = {v["fault"]: v for v in data["verdicts"] if v["learned"] == "learned_n25"}
    failure = by_fault.get("agent_failure")
    if failure is None:
        return []
    holds = failure["learned_cr_last"] >= 90
    return [{
        "claim": "Distributed coordination is robust to individual failures (the paper's motivation, section 1).",
        "verdict": "holds" if holds else "partly" if failure["learned_cr_last"] >= 50 else "does not hold",
        "evidence": f"learned n = 25 with {failure['learned_worst_level']:g} of the agents failed at step "
                    f"{data['failure_step']}: CR {failure['learned_cr_last']:.0f}% (none failed: "
                    f"{failure['learned_cr_first']:.0f}%); circumcenter {failure['baseline_cr_first']:.0f}% -> "
                    f"{failure['baseline_cr_last']:.0f}%; degrades {failure['verdict']} the circumcenter law",
        "figure": data["figures"][0],
    }]
