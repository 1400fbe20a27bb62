"""Robustness to faults: convergence rate and time against each fault's level.

Every fault is swept on its own, from zero (the perfect swarm) up, with the same initial
states and the same fault draws for every policy (paired). The centralized expert meets
the faults it can meet: failed agents still fail, while messages and local observations
are not what it acts on. Failed agents are excluded from the goal condition (rendezvous:
the diameter of the working agents).
"""

from __future__ import annotations

import math
from pathlib import Path

from swarm_rl.evaluation.evaluate import evaluate
from swarm_rl.transforms import Faults

# fault -> levels swept (the first is the fault-free setting)
LEVELS: dict[str, tuple[float, ...]] = {
    "message_dropout": (0.0, 0.25, 0.5, 0.75, 1.0),
    "message_noise": (0.0, 0.5, 1.0, 2.0),  # messages lie in [-1, 1]
    "agent_failure": (0.0, 0.1, 0.2, 0.3),
    "observation_noise": (0.0, 0.05, 0.1, 0.2),
    "visibility": (1.0, 0.95, 0.9, 0.85, 0.8),  # starts are connected at d_lim = 1
}
LABELS = {
    "message_dropout": "message dropout probability",
    "message_noise": "message noise std",
    "agent_failure": "fraction of failed agents",
    "observation_noise": "observation noise std",
    "visibility": "visibility radius",
}
FAILURE_STEP = 5  # agents fail once the swarm is under way
CR_TIE, TIME_TIE = 2.0, 0.05  # convergence-rate points, mean-time ratio


def fault_sweep(
    *,
    policies: list[str],
    num_agents: int = 20,
    trials: int = 25,
    seed: int = 1000,
    levels: dict[str, tuple[float, ...]] | None = None,
    failure_step: int = FAILURE_STEP,
    make_policy=None,
    progress: bool = True,
    env_kwargs: dict | None = None,
) -> list[dict]:
    """One row per (fault, level, policy) on rendezvous with ``num_agents`` agents;
    ``make_policy(name, env, channel=...)`` and ``env_kwargs`` as in :func:`evaluate`
    (default: by name/path)."""
    rows = []
    for fault, values in (levels or LEVELS).items():
        for level in values:
            extra = {"failure_step": failure_step} if fault == "agent_failure" and level else {}
            faults = Faults(**{fault: level}, **extra)
            cells = evaluate(task="rendezvous", policies=policies, agents=[num_agents], trials=trials,
                             seed=seed, faults=faults, make_policy=make_policy, progress=progress,
                             env_kwargs=env_kwargs)
            rows += [{"fault": fault, "level": level, **row} for row in cells]
    return rows


def degradation(rows: list[dict], policy: str, fault: str) -> dict[str, float]:
    """Convergence-rate drop (points) and mean-time ratio from no fault to the worst level."""
    cells = [r for r in rows if r["policy"] == policy and r["fault"] == fault]  # in sweep order
    first, last = cells[0], cells[-1]
    ratio = last["mean_time"] / first["mean_time"] if first["mean_time"] else math.nan
    return {"cr_drop": first["convergence_rate"] - last["convergence_rate"], "time_ratio": ratio,
            "cr_first": first["convergence_rate"], "cr_last": last["convergence_rate"],
            "worst_level": last["level"]}


def compare(rows: list[dict], learned: str, baseline: str = "circumcenter") -> list[dict]:
    """Per fault: does ``learned`` degrade more or less gracefully than ``baseline``?

    Graceful = the smaller convergence-rate drop from no fault to the worst level; within
    ``CR_TIE`` points, the smaller growth of the mean time (ratio worst / none) decides, and
    within ``TIME_TIE`` of each other they degrade "about as gracefully".
    """
    out = []
    for fault in dict.fromkeys(r["fault"] for r in rows):
        a, b = degradation(rows, learned, fault), degradation(rows, baseline, fault)
        if abs(a["cr_drop"] - b["cr_drop"]) > CR_TIE:
            verdict = "more gracefully than" if a["cr_drop"] < b["cr_drop"] else "less gracefully than"
        elif math.isnan(a["time_ratio"]) or math.isnan(b["time_ratio"]):
            verdict = "undecided (no successes at a level) against"
        elif abs(a["time_ratio"] - b["time_ratio"]) <= TIME_TIE:
            verdict = "about as gracefully as"
        else:
            verdict = "more gracefully than" if a["time_ratio"] < b["time_ratio"] else "less gracefully than"
        out.append({"fault": fault, "learned": learned, "baseline": baseline, "verdict": verdict,
                    **{f"learned_{k}": v for k, v in a.items()}, **{f"baseline_{k}": v for k, v in b.items()}})
    return out


def plot_fault_sweep(rows: list[dict], path: str | Path) -> Path:
    """Convergence rate (top) and mean t_RV of successful trials (bottom) against each fault."""
    from swarm_rl.evaluation.plots import plt

    faults = list(dict.fromkeys(r["fault"] for r in rows))
    fig, axes = plt.subplots(2, len(faults), figsize=(3.3 * len(faults), 6), constrained_layout=True,
                             squeeze=False)
    for col, fault in enumerate(faults):
        ax_cr, ax_t = axes[0, col], axes[1, col]
        for name in dict.fromkeys(r["policy"] for r in rows):
            cells = [r for r in rows if r["fault"] == fault and r["policy"] == name]
            x = [r["level"] for r in cells]
            label = Path(name).stem if name.endswith(".pt") else name
            ax_cr.plot(x, [r["convergence_rate"] for r in cells], marker="o", label=label)
            ax_t.errorbar(x, [r["mean_time"] for r in cells], yerr=[r["ci95_time"] for r in cells],
                          marker="o", capsize=3, label=label)
        ax_cr.set(title=LABELS.get(fault, fault), ylim=(-5, 105), ylabel="convergence rate [%]" if col == 0 else None)
        ax_t.set(xlabel=LABELS.get(fault, fault), ylabel="t_RV [steps] (successes, 95% CI)" if col == 0 else None)
        if fault == "visibility":
            ax_cr.invert_xaxis()
            ax_t.invert_xaxis()
        for ax in (ax_cr, ax_t):
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
