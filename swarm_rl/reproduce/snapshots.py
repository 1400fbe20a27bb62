"""100-agent rendezvous snapshots (paper Fig. res2): frames over time of the four policies
from the same initial state, with visibility circles and the farthest pair, and how far
each policy's diameter curve stays from the centralized expert's."""

from __future__ import annotations

import time
from pathlib import Path

import matplotlib.pyplot as plt
import torch

from swarm_rl import keys
from swarm_rl.tasks import make_env
from swarm_rl.evaluation import run_episodes
from swarm_rl.reproduce.common import Settings, LabelledPolicies
from swarm_rl.reproduce.figures import frame_grid, save

NAME = "snapshots"
TITLE = "100-agent rendezvous snapshots"
POLICIES = ["centralized", "circumcenter", "learned_n25", "learned_n0"]
FULL = {"agents": 100, "trials": 10, "steps": [0, 10, 20, 40, 100, 300], "max_steps": None}
QUICK = {"agents": 20, "trials": 2, "steps": [0, 5, 10, 20], "max_steps": 40}


def diameter_gap(d: torch.Tensor, d_ref: torch.Tensor, horizon: int) -> float:
    """Mean over trials and steps ``0..horizon`` of ``|d - d_ref|``.

    d, d_ref [T, B] diameters (the shorter padded with its last row) -> float
    """
    t = max(len(d), len(d_ref), horizon + 1)

    def pad(x: torch.Tensor) -> torch.Tensor:
        return torch.cat([x, x[-1:].expand(t - len(x), -1)])

    return (pad(d) - pad(d_ref))[: horizon + 1].abs().mean().item()


def run(out_dir: Path, settings: Settings) -> dict:
    t0 = time.perf_counter()
    size = QUICK if settings.quick else FULL
    policies = {"centralized": "centralized", "circumcenter": "circumcenter",
                "learned_n25": settings.checkpoints["learned_n25"], "learned_n0": settings.checkpoints["learned_n0"]}
    factory = LabelledPolicies(policies)
    frames, diameters, times = {}, {}, {}
    observe = factory.observation(*POLICIES)  # one env for every policy: the same starts
    for name in POLICIES:
        env = make_env("rendezvous", num_agents=size["agents"], batch_size=[size["trials"]],
                       seed=settings.seed, expert_labels=False, **observe)
        episodes = run_episodes(env, factory(name, env), max_steps=size["max_steps"], record=True)
        frames[name] = episodes.frames
        diameters[name] = torch.stack([f[keys.DIAMETER].reshape(-1) for f in episodes.frames])  # [T, B]
        times[name] = episodes.times.tolist()
    folder = Path(out_dir) / NAME
    grid = frame_grid(frames, size["steps"], folder / "snapshots.png", env=env)
    reference = torch.tensor(times["centralized"], device="cpu")
    horizon = int(2 * reference.nan_to_num(len(diameters["centralized"]) - 1).max().item())
    gaps = {n: diameter_gap(diameters[n], diameters["centralized"], horizon) for n in POLICIES}
    curves = _plot_diameters(diameters, folder / "diameters.png", agents=size["agents"])
    return {
        "title": TITLE, "agents": size["agents"], "trials": size["trials"], "steps": size["steps"],
        "seed": settings.seed, "times": times, "gap_horizon": horizon, "diameter_gap": gaps,
        "figures": [str(grid.relative_to(out_dir)), str(curves.relative_to(out_dir))],
        "wall_s": time.perf_counter() - t0,
    }


def _plot_diameters(diameters: dict, path: Path, *, agents: int) -> Path:
    fig, ax = plt.subplots(figsize=(6, 3.6), constrained_layout=True)
    for name, d in diameters.items():
        ax.plot(d.median(1).values.numpy(), label=name)
        ax.fill_between(range(len(d)), d.quantile(0.1, 1).numpy(), d.quantile(0.9, 1).numpy(), alpha=0.15)
    ax.set(xlabel="step", ylabel="swarm diameter", yscale="log", title=f"K = {agents}: median and 10-90% band")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save(fig, path)


def markdown(data: dict) -> str:
    row = " | ".join(f"{data['diameter_gap'][n]:.2f}" for n in POLICIES)
    conv = " | ".join(f"{sum(t == t for t in data['times'][n])}/{data['trials']}" for n in POLICIES)
    return (
        f"K = {data['agents']}, seed {data['seed']}; the grid shows trial 0 at steps {data['steps']} "
        "(circles: visibility range; red line: the farthest pair). The table measures the behaviour "
        f"over {data['trials']} trials: the mean |diameter - centralized diameter| over steps "
        f"0..{data['gap_horizon']} (twice the expert's slowest t_RV).\n\n"
        f"| | {' | '.join(POLICIES)} |\n|---|{'---|' * len(POLICIES)}\n"
        f"| diameter gap to centralized | {row} |\n| converged | {conv} |\n\n"
        f"![snapshots]({data['figures'][0]})\n\n![diameters]({data['figures'][1]})\n"
    )


def claims(data: dict) -> list[dict]:
    g = data["diameter_gap"]
    ratio = g["learned_n0"] / max(g["learned_n25"], 1e-9)
    return [{
        "claim": "With communication the learned policy resembles the centralized policy's behaviour "
                 "significantly better than without (Fig. res2).",
        "verdict": "holds" if ratio >= 2 else "partly" if ratio > 1 else "does not hold",
        "evidence": f"mean diameter gap to the expert over {data['trials']} trials at K = {data['agents']}: "
                    f"n = 25 {g['learned_n25']:.2f}, n = 0 {g['learned_n0']:.2f} ({ratio:.1f}x; holds: >= 2x), "
                    f"circumcenter {g['circumcenter']:.2f}",
        "figure": data["figures"][1],
    }]
