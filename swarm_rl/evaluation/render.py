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
from swarm_rl.tasks import get_task  # noqa: E402


def _limits(frames, env) -> tuple[float, float, float, float]:
    pts = [f[keys.POSITIONS][0] for f in frames]
    pts += [frames[0][key][0].reshape(-1, 2) for key in get_task(env.task).landmarks if key in frames[0].keys(True)]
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
    title = get_task(env.task).overlay(ax, frame, env)
    ax.scatter(s[:, 0], s[:, 1], s=12, c="tab:blue", zorder=3)
    ax.set_aspect("equal")
    ax.set_title(title if step is None else f"t = {step}: {title}", fontsize=9)
    ax.tick_params(labelsize=7)


def frame_image(frame, *, env, step: int | None = None) -> np.ndarray:
    """env 0 of one frame as an RGB image [H, W, 3] uint8 (a PettingZoo ``render()``)."""
    fig, ax = plt.subplots(figsize=(4, 4), dpi=80)
    x0, x1, y0, y1 = _limits([frame], env)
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
    x0, x1, y0, y1 = _limits(frames, env)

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
    x0, x1, y0, y1 = _limits(frames, env)
    for ax, s in zip(axes[0], steps):
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        draw_frame(ax, frames[s], env=env, step=s)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
