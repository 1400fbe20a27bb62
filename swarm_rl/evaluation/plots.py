"""Figures of evaluation results."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.ticker import NullFormatter, ScalarFormatter  # noqa: E402

from swarm_rl.tasks import get_task  # noqa: E402


def label_agent_axis(ax, ks) -> None:
    """A logarithmic K axis labelled at the measured K values only (plain numbers, no minor
    tick labels, which overlap on a short log axis)."""
    ax.set_xscale("log")
    ax.set_xticks(sorted(set(ks)))
    ax.xaxis.set_major_formatter(ScalarFormatter())
    ax.xaxis.set_minor_formatter(NullFormatter())


def plot_results(rows: list[dict], path: str | Path) -> Path:
    """Mean time (successful trials, error bar = std) and convergence rate against K."""
    fig, (ax_t, ax_cr) = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    tasks = sorted({r["task"] for r in rows})
    for task in tasks:
        for name in dict.fromkeys(r["policy"] for r in rows if r["task"] == task):
            cell = sorted((r for r in rows if r["task"] == task and r["policy"] == name),
                          key=lambda r: r["num_agents"])
            k = [r["num_agents"] for r in cell]
            label = name if len(tasks) == 1 else f"{task}: {name}"
            ax_t.errorbar(k, [r["mean_time"] for r in cell], yerr=[r["std_time"] for r in cell],
                          marker="o", capsize=3, label=label)
            ax_cr.plot(k, [r["convergence_rate"] for r in cell], marker="o", label=label)
    time_name = get_task(tasks[0]).time_name if len(tasks) == 1 else "time"
    ax_t.set(xlabel="number of agents K", ylabel=f"{time_name} [steps] (successful trials)",
             title="completion time")
    ax_cr.set(xlabel="number of agents K", ylabel="convergence rate [%]", ylim=(-5, 105), title="convergence rate")
    for ax in (ax_t, ax_cr):
        label_agent_axis(ax, [r["num_agents"] for r in rows])
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    path = Path(path)
    fig.savefig(path, dpi=120, bbox_inches="tight")  # long policy names (checkpoint paths) stay in
    plt.close(fig)
    return path
