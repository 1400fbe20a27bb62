"""Draw swarm episodes: animated GIFs and PNG grids of chosen frames."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from matplotlib.animation import FuncAnimation, PillowWriter  # noqa: E402
from matplotlib.collections import EllipseCollection  # noqa: E402

from swarm_rl import keys  # noqa: E402
from swarm_rl.core.geometry import farthest_pair  # noqa: E402


def _limits(frames) -> tuple[float, float, float, float]:
    pts = [f[keys.POSITIONS][0] for f in frames]
    if keys.TARGETS in frames[0].keys(True):
        pts.append(frames[0][keys.TARGETS][0])
    allp = torch.cat(pts)
    lo, hi = allp.min(0).values - 1.1, allp.max(0).values + 1.1
    return lo[0].item(), hi[0].item(), lo[1].item(), hi[1].item()


def draw_frame(ax, frame, *, env, step: int | None = None) -> None:
    """Agents, their visibility circles, and the task's overlay for env 0 of a frame."""
    s = frame[keys.POSITIONS][0].cpu().numpy()
    d = 2 * env.d_lim
    ax.add_collection(EllipseCollection(
        d, d, 0.0, units="xy", offsets=s, offset_transform=ax.transData,
        facecolors="none", edgecolors="tab:blue", alpha=0.15, linewidths=0.6,
    ))
    if keys.TARGETS in frame.keys(True):
        targets = frame[keys.TARGETS][0]
        gap = (targets.unsqueeze(0) - frame[keys.POSITIONS][0].unsqueeze(1)).norm(dim=-1)
        covered = (gap < env.eps).any(0).cpu().numpy()
        t = targets.cpu().numpy()
        ax.scatter(t[covered, 0], t[covered, 1], marker="D", s=30, c="tab:green", label="covered")
        ax.scatter(t[~covered, 0], t[~covered, 1], marker="D", s=30, facecolors="none",
                   edgecolors="tab:red", label="uncovered")
        title = f"covered {int(covered.sum())}/{len(t)}"
    else:
        i, j = farthest_pair(frame[keys.POSITIONS][:1])[0].tolist()
        ax.plot(s[[i, j], 0], s[[i, j], 1], color="tab:red", lw=1.2)
        title = f"diameter {frame[keys.DIAMETER][0].item():.2f}"
    ax.scatter(s[:, 0], s[:, 1], s=12, c="tab:blue", zorder=3)
    ax.set_aspect("equal")
    ax.set_title(title if step is None else f"t = {step}: {title}", fontsize=9)
    ax.tick_params(labelsize=7)


def frame_image(frame, *, env, step: int | None = None) -> np.ndarray:
    """env 0 of one frame as an RGB image [H, W, 3] uint8 (a PettingZoo ``render()``)."""
    fig, ax = plt.subplots(figsize=(4, 4), dpi=80)
    x0, x1, y0, y1 = _limits([frame])
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    draw_frame(ax, frame, env=env, step=step)
    fig.canvas.draw()
    image = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    plt.close(fig)
    return image


def save_animation(frames, path: str | Path, *, env, fps: int = 8) -> Path:
    """A GIF of env 0 over all recorded frames."""
    fig, ax = plt.subplots(figsize=(5, 5))
    x0, x1, y0, y1 = _limits(frames)

    def update(i):
        ax.clear()
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        draw_frame(ax, frames[i], env=env, step=i)

    anim = FuncAnimation(fig, update, frames=len(frames))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    anim.save(path, writer=PillowWriter(fps=fps))
    plt.close(fig)
    return path


def save_frames(frames, steps: Sequence[int], path: str | Path, *, env) -> Path:
    """A PNG with one panel per chosen step (clamped to the recorded episode)."""
    steps = sorted({min(max(s, 0), len(frames) - 1) for s in steps})
    fig, axes = plt.subplots(1, len(steps), figsize=(3.2 * len(steps), 3.4), squeeze=False,
                             constrained_layout=True)
    x0, x1, y0, y1 = _limits(frames)
    for ax, s in zip(axes[0], steps):
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        draw_frame(ax, frames[s], env=env, step=s)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
