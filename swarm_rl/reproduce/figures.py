"""Figures of the reproduce sections (the episode drawing itself is ``evaluation.render``)."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from swarm_rl.evaluation.plots import label_agent_axis  # noqa: E402
from swarm_rl.evaluation.render import draw_frame  # noqa: E402


def plot_with_intervals(rows: list[dict], path: str | Path, *, policies: list[str], time_name: str,
                        title: str = "") -> Path:
    """Mean time (successful trials, bar = 95% t-interval) and convergence rate (bar = 95%
    Wilson interval) against K, one line per policy. The time axis is logarithmic and spans
    the means; a wider interval (few successes) runs off the axes rather than squash them."""
    fig, (ax_t, ax_cr) = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    means = [r["mean_time"] for r in rows if not math.isnan(r["mean_time"])]
    for i, name in enumerate(policies):
        cells = sorted((r for r in rows if r["policy"] == name), key=lambda r: r["num_agents"])
        k = [r["num_agents"] * (1 + 0.02 * (i - len(policies) / 2)) for r in cells]  # dodge
        mean = [r["mean_time"] for r in cells]
        lo = [max(0.0, m - r["time_lo"]) if not math.isnan(r["time_lo"]) else 0 for m, r in zip(mean, cells)]
        hi = [max(0.0, r["time_hi"] - m) if not math.isnan(r["time_hi"]) else 0 for m, r in zip(mean, cells)]
        lo = [min(d, 0.99 * m) if not math.isnan(m) else 0 for d, m in zip(lo, mean)]  # log axis: stay > 0
        ax_t.errorbar(k, mean, yerr=[lo, hi], marker="o", capsize=3, label=name)
        cr = [r["convergence_rate"] for r in cells]
        ax_cr.errorbar(k, cr, yerr=[[max(0.0, c - r["cr_lo"]) for c, r in zip(cr, cells)],
                                    [max(0.0, r["cr_hi"] - c) for c, r in zip(cr, cells)]],
                       marker="o", capsize=3, label=name)
    ax_t.set(xlabel="number of agents K", ylabel=f"{time_name} [steps] (successful trials)",
             yscale="log", title="completion time (95% t-interval)")
    if means:
        ax_t.set_ylim(0.7 * min(means), 1.5 * max(means))
    ax_cr.set(xlabel="number of agents K", ylabel="convergence rate [%]", ylim=(-5, 105),
              title="convergence rate (95% Wilson interval)")
    for ax in (ax_t, ax_cr):
        label_agent_axis(ax, [r["num_agents"] for r in rows if r["policy"] in policies])
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    if title:
        fig.suptitle(title)
    return save(fig, path)


def frame_grid(episodes: dict[str, list], steps: list[int], path: str | Path, *, env, dpi: int = 90) -> Path:
    """Rows = policies, columns = steps (clamped to each episode), one shared view per row."""
    fig, axes = plt.subplots(len(episodes), len(steps), figsize=(2.6 * len(steps), 2.7 * len(episodes)),
                             squeeze=False, constrained_layout=True)
    for row, (name, frames) in zip(axes, episodes.items()):
        pts = [f["state", "positions"][0] for f in frames]
        lo = min(p.min().item() for p in pts) - 1.1
        hi = max(p.max().item() for p in pts) + 1.1
        for ax, s in zip(row, steps):
            s = min(s, len(frames) - 1)
            ax.set_xlim(lo, hi)
            ax.set_ylim(lo, hi)
            draw_frame(ax, frames[s], env=env, step=s)
        row[0].set_ylabel(name, fontsize=10)
    return save(fig, path, dpi=dpi)


def save(fig, path: str | Path, *, dpi: int = 110) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
