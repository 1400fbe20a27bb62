"""Rendezvous performance against K (paper Fig. res1): t_RV and convergence rate of the
centralized expert, the circumcenter law and the learned policy with (n = 25) and without
(n = 0) communication, 95% intervals, paired initial states at every K."""

from __future__ import annotations

import math
import time
from pathlib import Path

from swarm_rl.reproduce.common import Settings, cell, checkpoint_info, evaluate_labelled, hold_table, markdown_table
from swarm_rl.reproduce.figures import plot_with_intervals

NAME = "performance"
TITLE = "Rendezvous performance against K"
POLICIES = ["centralized", "circumcenter", "learned_n25", "learned_n0"]
# K -> trials. K = 200 costs about 6 s per trial for the policies that never converge
# (500 steps of a 200-agent swarm), so it gets fewer trials.
FULL_TRIALS = {10: 50, 20: 50, 50: 50, 100: 50, 200: 25}
QUICK_TRIALS = {10: 3, 20: 3}
# Converged trials run this many steps past t_RV: a controller must keep the swarm met
# (hold: the goal held all along and the centroid moved <= 0.5 d_lim; not a paper metric).
HOLD_STEPS, QUICK_HOLD_STEPS = 300, 5


def run(out_dir: Path, settings: Settings) -> dict:
    t0 = time.perf_counter()
    trials = QUICK_TRIALS if settings.quick else FULL_TRIALS
    policies = {"centralized": "centralized", "circumcenter": "circumcenter",
                "learned_n25": settings.checkpoints["learned_n25"],
                "learned_n0": settings.checkpoints["learned_n0"]}
    hold_steps = QUICK_HOLD_STEPS if settings.quick else HOLD_STEPS
    rows = evaluate_labelled(task="rendezvous", policies=policies, trials_per_k=trials,
                             seed=settings.seed, progress=settings.progress, hold_steps=hold_steps,
                             workers=settings.workers)
    figure = plot_with_intervals(rows, Path(out_dir) / NAME / "performance.png", policies=POLICIES,
                                 time_name="t_RV", title=f"rendezvous, seed {settings.seed}")
    return {
        "title": TITLE, "rows": rows, "policies": POLICIES, "seed": settings.seed, "hold_steps": hold_steps,
        "trials_per_k": trials, "figures": [str(figure.relative_to(out_dir))],
        "checkpoints": [checkpoint_info(policies[p]) for p in ("learned_n25", "learned_n0")],
        "wall_s": time.perf_counter() - t0,
    }


def markdown(data: dict) -> str:
    return (
        f"Evaluation seed {data['seed']}: at each K every policy starts from the same initial states. "
        "Cells: convergence rate [95% Wilson interval] / mean t_RV in steps over the successful "
        "trials [95% t-interval].\n\n"
        + markdown_table(data["rows"], data["policies"]) + "\n\n"
        + f"![performance]({data['figures'][0]})\n"
        + (f"\nHold (not a paper metric): of the converged trials, the share whose swarm stayed met "
           f"for {data['hold_steps']} more steps with its centroid within 0.5 d_lim / the largest "
           "centroid drift in that window (d_lim).\n\n" + hold_table(data["rows"], data["policies"]) + "\n"
           if data.get("hold_steps") else "")
    )


def _better(a: dict, b: dict) -> bool:
    """``a`` outperforms ``b``: converges more often, or as often and faster."""
    if a["convergence_rate"] != b["convergence_rate"]:
        return a["convergence_rate"] > b["convergence_rate"]
    return not math.isnan(a["mean_time"]) and (math.isnan(b["mean_time"]) or a["mean_time"] < b["mean_time"])


def _poor(r: dict, expert: dict) -> bool:
    """Below 90% convergence, or more than 1.25x the expert's mean time."""
    return r["convergence_rate"] < 90 or not r["mean_time"] <= 1.25 * expert["mean_time"]


def training_sizes(config: dict) -> list[int]:
    """The swarm sizes K a policy file's training config collected (``env.num_agents`` and
    those of ``env.mix``), ascending."""
    env = config.get("env") or {}
    sizes = {env.get("num_agents"), *(entry.get("num_agents") for entry in env.get("mix") or [])}
    return sorted(k for k in sizes if isinstance(k, int))


def claims(data: dict) -> list[dict]:
    rows, fig = data["rows"], data["figures"][0]
    ks = sorted({r["num_agents"] for r in rows})
    better = [k for k in ks if _better(cell(rows, "learned_n25", k), cell(rows, "circumcenter", k))]
    separated = [k for k in better if cell(rows, "learned_n25", k)["cr_lo"] > cell(rows, "circumcenter", k)["cr_hi"]
                 or cell(rows, "learned_n25", k)["time_hi"] < cell(rows, "circumcenter", k)["time_lo"]]
    poor = [k for k in ks if _poor(cell(rows, "learned_n0", k), cell(rows, "centralized", k))]
    first, last = cell(rows, "learned_n25", ks[0]), cell(rows, "learned_n25", ks[-1])
    drop = first["convergence_rate"] - last["convergence_rate"]
    upto100 = [cell(rows, "learned_n25", k) for k in ks if k <= 100]
    crs = ", ".join(f"K={k}: {cell(rows, 'learned_n25', k)['convergence_rate']:.0f}%" for k in ks)
    sizes = training_sizes(data["checkpoints"][0].get("config") or {})
    trained = f"; this n = 25 policy was trained on K = {sizes}" if sizes else ""
    return [
        {"claim": "The learned policy with communication outperforms the circumcenter law for every K tested.",
         "verdict": "holds" if len(better) == len(ks) else "partly" if 2 * len(better) >= len(ks) else "does not hold",
         "evidence": f"better (higher CR, or equal CR and lower mean t_RV) at K = {better} of {ks}; "
                     f"95% intervals separated at K = {separated}", "figure": fig},
        {"claim": "Without communication the learned policy performs poorly under almost all circumstances.",
         "verdict": "holds" if len(poor) >= len(ks) - 1 else "partly" if 2 * len(poor) >= len(ks) else "does not hold",
         "evidence": f"n = 0 poor (CR < 90% or mean t_RV > 1.25x the expert's) at K = {poor} of {ks}; CR "
                     + ", ".join(f"{cell(rows, 'learned_n0', k)['convergence_rate']:.0f}%" for k in ks), "figure": fig},
        {"claim": "The convergence rate drops for large K not seen in training (trained on K = 10).",
         "verdict": "holds" if drop >= 20 and last["cr_hi"] < first["cr_lo"] else "partly" if drop > 0 else "does not hold",
         "evidence": f"learned n = 25 CR {crs} (drop {drop:.0f} points from K = {ks[0]} to K = {ks[-1]}){trained}",
         "figure": fig},
        {"claim": "Reasonable scalability: trained with 10 agents, effective on up to 100.",
         "verdict": "holds" if all(r["convergence_rate"] >= 90 for r in upto100)
                    else "partly" if upto100[-1]["convergence_rate"] >= 50 else "does not hold",
         "evidence": f"learned n = 25 CR {crs} (holds: >= 90% at every K <= 100; partly: >= 50% at the largest K <= 100)"
                     f"{trained}", "figure": fig},
    ]
