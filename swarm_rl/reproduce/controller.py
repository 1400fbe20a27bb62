"""Beyond the paper: the shipped policies as controllers, alone (the network's most likely
action) and as a robot would run them, behind the connectivity shield and the task's guard
(``shield:guard:NAME`` for rendezvous, ``guard:NAME`` for particle assignment), against the
controller targets: the swarm stays met, every start family converges, large swarms
converge, particle assignment converges at K = 50 and beats the hold policy behind the
guard (``guard:hold``, what the guard does on its own). Every target is checked for the
policy alone and for the wrapped stack; every verdict is computed from the tables of this
run (:func:`targets`)."""

from __future__ import annotations

import math
import time
from pathlib import Path

import matplotlib.pyplot as plt
from omegaconf import OmegaConf

from swarm_rl.envs.starts import START_FAMILIES
from swarm_rl.reproduce.common import (
    Settings,
    cell,
    checkpoint_info,
    evaluate_labelled,
    hold_table,
    markdown_table,
    relative_path,
)
from swarm_rl.reproduce.figures import plot_with_intervals, save

NAME = "controller"
TITLE = "Beyond the paper: the policies as controllers, alone and behind the shield and the guard"
# label -> (wrapper, shipped policy of Settings.checkpoints); "" is the policy alone
DEPLOYED = {"learned_n25": ("", "learned_n25"), "deployed_n25": ("shield:guard:", "learned_n25"),
            "learned_pa_n25": ("", "learned_pa_n25"), "deployed_pa_n25": ("guard:", "learned_pa_n25"),
            "learned_pa_n25_k20": ("", "learned_pa_n25_k20"), "deployed_pa_n25_k20": ("guard:", "learned_pa_n25_k20")}
CONTROL = {"guard_hold": "guard:hold"}  # label -> policy: the guard driving a policy that never moves
RV_CONTROLLERS = ["learned_n25", "deployed_n25"]  # each checked against every rendezvous target
PA_CONTROLLERS = ["learned_pa_n25", "deployed_pa_n25", "learned_pa_n25_k20", "deployed_pa_n25_k20"]
RV_POLICIES = ["centralized", *RV_CONTROLLERS]
PA_POLICIES = ["centralized", *PA_CONTROLLERS, *CONTROL]
# (full, quick) sizes: K -> trials
STARTS_TRIALS = ({50: 20, 100: 20}, {10: 2})
QUICK_STARTS = ("line",)
HOLD_TRIALS = ({10: 25, 20: 25, 50: 25, 100: 25}, {10: 2})
HOLD_STEPS = (300, 5)
SIZE_TRIALS = ({200: 25, 500: 25}, {20: 2})
PA_TRIALS = ({5: 100, 10: 100, 15: 100, 20: 100, 50: 100, 100: 25}, {5: 2, 10: 2})
TARGETS_FILE = Path(__file__).with_name("targets.yaml")  # the thresholds targets() checks


def load_targets(path: Path = TARGETS_FILE) -> dict:
    """The controller targets of ``path`` as plain values; a ValueError names a missing field."""
    values = OmegaConf.to_container(OmegaConf.load(path))
    needed = ("hold_min", "starts_min", "starts_ratio", "p95_ratio", "size_min", "assignment")
    missing = [name for name in needed if name not in values]
    if missing:
        raise ValueError(f"{path}: missing target field {missing[0]!r}")
    return values


def run(out_dir: Path, settings: Settings) -> dict:
    t0 = time.perf_counter()
    pick = 1 if settings.quick else 0
    files = {label: settings.checkpoints[key] for label, (_, key) in DEPLOYED.items()}
    names = {"centralized": "centralized", **CONTROL,
             **{label: DEPLOYED[label][0] + str(f) for label, f in files.items()}}
    rv, pa = ({label: names[label] for label in labels} for labels in (RV_POLICIES, PA_POLICIES))
    common = dict(seed=settings.seed, progress=settings.progress, workers=settings.workers)
    starts = {family: evaluate_labelled(task="rendezvous", policies=rv, trials_per_k=STARTS_TRIALS[pick],
                                        env_kwargs={"start": family}, **common)
              for family in (QUICK_STARTS if settings.quick else START_FAMILIES)}
    hold = evaluate_labelled(task="rendezvous", policies=rv, trials_per_k=HOLD_TRIALS[pick],
                             hold_steps=HOLD_STEPS[pick], **common)
    size = evaluate_labelled(task="rendezvous", policies=rv, trials_per_k=SIZE_TRIALS[pick], **common)
    assignment = evaluate_labelled(task="particle_assignment", policies=pa, trials_per_k=PA_TRIALS[pick], **common)
    folder = Path(out_dir) / NAME
    figures = [_plot_starts(starts, folder / "starts.png"),
               plot_with_intervals(assignment, folder / "assignment.png", policies=PA_POLICIES, time_name="t_PA",
                                   title=f"particle assignment behind the guard, seed {settings.seed}")]
    return {
        "title": TITLE, "seed": settings.seed, "starts": starts, "hold": hold,
        "policies": {**{label: DEPLOYED[label][0] + relative_path(f) for label, f in files.items()}, **CONTROL},
        "hold_steps": HOLD_STEPS[pick], "size": size, "assignment": assignment,
        "figures": [str(f.relative_to(out_dir)) for f in figures],
        "checkpoints": [checkpoint_info(f) for f in dict.fromkeys(files.values())],
        "wall_s": time.perf_counter() - t0,
    }


def _ratio(rows: list[dict], policy: str, k: int) -> float:
    """Mean time of ``policy`` over the expert's at ``k`` (NaN if either never converged)."""
    return cell(rows, policy, k)["mean_time"] / cell(rows, "centralized", k)["mean_time"]


def _plot_starts(starts: dict, path: Path) -> Path:
    """Per start family, K and rendezvous controller (alone, wrapped): CR and mean t_RV over
    the expert's."""
    families = list(starts)
    ks = sorted({r["num_agents"] for rows in starts.values() for r in rows})
    bars = [(label, k) for label in RV_CONTROLLERS for k in ks]
    fig, (ax_cr, ax_t) = plt.subplots(1, 2, figsize=(12, 3.8), constrained_layout=True)
    width = 0.8 / len(bars)
    for i, (label, k) in enumerate(bars):
        x = [j + (i - (len(bars) - 1) / 2) * width for j in range(len(families))]
        name = f"{label}, K = {k}"
        ax_cr.bar(x, [cell(starts[f], label, k)["convergence_rate"] for f in families], width, label=name)
        ax_t.bar(x, [_ratio(starts[f], label, k) for f in families], width, label=name)
    goal = load_targets()
    ax_cr.axhline(goal["starts_min"], color="black", lw=0.8, ls="--")
    ax_t.axhline(goal["starts_ratio"], color="black", lw=0.8, ls="--")
    ax_t.axhline(1.0, color="gray", lw=0.6)
    ax_cr.set(ylabel="convergence rate [%]", ylim=(0, 105), title="CR (target: dashed)")
    ax_t.set(ylabel="mean t_RV / expert's", title="time over the expert's (target: dashed)")
    for ax in (ax_cr, ax_t):
        ax.set_xticks(range(len(families)), families, rotation=30)
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3, axis="y")
    return save(fig, path)


def targets(data: dict, goal: dict | None = None) -> list[dict]:
    """The controller targets (``goal``, default :data:`TARGETS_FILE`), each ``{"target",
    "figure", "verdict"}`` with the verdict "met" or "missed" computed from the run's rows."""
    goal = load_targets() if goal is None else goal
    hold_min, starts_min, starts_ratio, p95_ratio = (goal[k] for k in ("hold_min", "starts_min", "starts_ratio",
                                                                      "p95_ratio"))
    size_min = {int(k): v for k, v in goal["size_min"].items()}
    pa = goal["assignment"]
    out = []

    def add(target: str, ok: bool, figure: str):
        out.append({"target": target, "figure": figure, "verdict": "met" if ok else "missed"})

    for label in RV_CONTROLLERS:
        _rendezvous_targets(add, data, label, hold_min=hold_min, starts_min=starts_min, starts_ratio=starts_ratio,
                            p95_ratio=p95_ratio, size_min=size_min)
    rows = data["assignment"]
    ks = sorted({r["num_agents"] for r in rows})
    small, large = [k for k in ks if k <= pa["small_k"]], [k for k in ks if pa["small_k"] < k <= pa["large_k"]]
    for policy in PA_CONTROLLERS:
        for group, least, limit in ((small, pa["small_min"], pa["small_ratio"]),
                                    (large, pa["large_min"], pa["large_ratio"])):
            if not group:
                continue
            cells = [(k, cell(rows, policy, k)["convergence_rate"], _ratio(rows, policy, k)) for k in group]
            add(f"Particle assignment, {policy}: CR >= {least}% within {limit}x at K = {group}",
                all(cr >= least and ratio <= limit for _, cr, ratio in cells),
                ", ".join(f"K = {k}: {cr:.0f}% / {ratio:.2f}x" for k, cr, ratio in cells))
        for control in CONTROL:
            pairs = [(k, cell(rows, policy, k), cell(rows, control, k)) for k in ks]
            add(f"Particle assignment, {policy}: beats {CONTROL[control]} at every K (CR at least its, "
                "mean t_PA below its)",
                all(a["convergence_rate"] >= b["convergence_rate"] and a["mean_time"] < b["mean_time"]
                    for _, a, b in pairs),
                ", ".join(f"K = {k}: {a['convergence_rate']:.0f}% / {a['mean_time']:.1f} against "
                          f"{b['convergence_rate']:.0f}% / {b['mean_time']:.1f}" for k, a, b in pairs))
    return out


def _rendezvous_targets(add, data: dict, label: str, *, hold_min, starts_min, starts_ratio, p95_ratio,
                        size_min) -> None:
    """The rendezvous targets of one controller (``label``), each through ``add``."""
    hold = [r for r in data["hold"] if r["policy"] == label]
    add(f"{label}, hold: >= {hold_min}% of converged swarms stay met {data['hold_steps']} steps, centroid "
        "within 0.5 d_lim", all(r["hold_rate"] >= hold_min for r in hold),
        ", ".join(f"K = {r['num_agents']}: {r['hold_rate']:.0f}%" for r in hold))
    worst = [(f, k, cell(rows, label, k)["convergence_rate"], _ratio(rows, label, k))
             for f, rows in data["starts"].items() for k in sorted({r["num_agents"] for r in rows})]
    lowest, slowest = min(worst, key=lambda w: w[2]), max(worst, key=lambda w: w[3] if w[3] == w[3] else math.inf)
    add(f"{label}, start families: CR >= {starts_min}% within {starts_ratio}x the expert's mean on every family "
        "and K", all(cr >= starts_min and ratio <= starts_ratio for _, _, cr, ratio in worst),
        f"{len(data['starts'])} families; lowest CR {lowest[2]:.0f}% ({lowest[0]}, K = {lowest[1]}), "
        f"largest time ratio {slowest[3]:.2f}x ({slowest[0]}, K = {slowest[1]})")
    k_top = max(r["num_agents"] for r in hold)
    p95, expert = cell(data["hold"], label, k_top)["p95_time"], cell(data["hold"], "centralized", k_top)["mean_time"]
    add(f"{label}, tail: at the largest K the 95th percentile of t_RV <= {p95_ratio}x the expert's mean",
        p95 <= p95_ratio * expert, f"K = {k_top}: p95 {p95:.0f} against {p95_ratio * expert:.1f}")
    for r in (r for r in data["size"] if r["policy"] == label):
        k = r["num_agents"]
        least = size_min.get(k, max(size_min.values()))
        add(f"{label}, size: CR >= {least}% at K = {k}", r["convergence_rate"] >= least,
            f"{r['convergence_rate']:.0f}% of {r['trials']}, mean {r['mean_time']:.1f} "
            f"(expert {cell(data['size'], 'centralized', k)['mean_time']:.1f})")


def _starts_table(starts: dict) -> str:
    ks = sorted({r["num_agents"] for rows in starts.values() for r in rows})
    heads = [f"{label}, K = {k}" for label in RV_CONTROLLERS for k in ks]
    lines = ["| start | " + " | ".join(heads) + " |", "|---|" + "---|" * len(heads)]
    for family, rows in starts.items():
        cells = []
        for label in RV_CONTROLLERS:
            for k in ks:
                r = cell(rows, label, k)
                cells.append(f"{r['convergence_rate']:.0f} / {r['mean_time']:.1f} ({_ratio(rows, label, k):.2f}x)")
        lines.append(f"| {family} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _shares_table(rows: list[dict], labels: list[str]) -> str:
    """Per K and policy (the expert left out): the shares of agent-steps up to the goal that the
    shield and the guard changed (``-``: not wrapped), and the start's links lost (summed over
    the trials)."""
    labels = [label for label in labels if label != "centralized"]
    ks = sorted({r["num_agents"] for r in rows})
    lines = ["| K | " + " | ".join(f"{label}: shield % / guard % / lost links" for label in labels) + " |",
             "|---:|" + "---|" * len(labels)]
    for k in ks:
        cells = []
        for label in labels:
            r = cell(rows, label, k)
            cells.append(" / ".join("-" if v != v else f"{v:.1f}" for v in (r.get("shield_pct", math.nan),
                                                                            r.get("guard_pct", math.nan)))
                         + f" / {r.get('lost_start_links', 0)}")
        lines.append(f"| {k} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def markdown(data: dict) -> str:
    policies = "; ".join(f"`{label}` = `{name}`" for label, name in data["policies"].items())
    rows = "\n".join(f"| {t['target']} | {t['figure']} | **{t['verdict']}** |" for t in targets(data))
    return (
        "Not in the paper: the shipped policies as controllers, alone (`learned_*`: the network's most "
        "likely action) and as a robot would run them (`deployed_*`). The connectivity shield "
        "filters actions so that no link of the start breaks; the guard replaces an action where the "
        "agent's own view shows it wrong (docs/guide.md, \"The guard\"); `guard_hold` is the guard "
        "driving a policy that always holds, what the guard achieves on its own. The `shield %` and "
        "`guard %` columns of the tables are the shares of agent-steps each wrapper changed. "
        "Policies: " + policies
        + f". Evaluation seed {data['seed']}, most likely action, paired initial states per K.\n\n"
        + "| target | measured | verdict |\n|---|---|---|\n" + rows
        + "\n\n(The training-seed targets need three trainings each: docs/results/controller_guard, "
        "docs/results/assignment_guard.)\n\n"
        + "Rendezvous from every start family (same density as the disc, connected; CR % / mean t_RV "
        "(x the expert's)):\n\n"
        + _starts_table(data["starts"]) + f"\n\n![starts]({data['figures'][0]})\n\n"
        + f"Rendezvous hold after the goal ({data['hold_steps']} steps; hold % of the converged trials / "
        "largest centroid drift, d_lim) and convergence, disc starts:\n\n"
        + hold_table(data["hold"], RV_POLICIES) + "\n\n" + markdown_table(data["hold"], RV_POLICIES) + "\n\n"
        + "Larger swarms, disc starts:\n\n" + markdown_table(data["size"], RV_POLICIES) + "\n\n"
        + "What the wrappers changed, and the links lost (disc starts):\n\n" + _shares_table(data["hold"] + data["size"], RV_POLICIES)
        + "\n\n"
        + "Particle assignment, alone and behind the guard (`*_k20`: trained on K = 20, an extension "
        "of the paper's K = 10):\n\n" + markdown_table(data["assignment"], PA_POLICIES) + "\n\n"
        + _shares_table(data["assignment"], PA_POLICIES)
        + f"\n\n![assignment]({data['figures'][1]})\n"
    )


def claims(data: dict) -> list[dict]:
    """None: this section checks targets beyond the paper (:func:`targets`), not its claims."""
    return []
