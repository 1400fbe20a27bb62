"""One animated episode per task (GIF) of the learned policies."""

from __future__ import annotations

import time
from pathlib import Path

import torch

from swarm_rl.tasks import make_env
from swarm_rl.evaluation import run_episodes
from swarm_rl.evaluation.render import save_animation
from swarm_rl.reproduce.common import Settings, LabelledPolicies

NAME = "animations"
TITLE = "Animations"
FULL = {"rendezvous": 50, "particle_assignment": 10, "max_steps": 120}
QUICK = {"rendezvous": 10, "particle_assignment": 3, "max_steps": 15}


def run(out_dir: Path, settings: Settings) -> dict:
    t0 = time.perf_counter()
    size = QUICK if settings.quick else FULL
    episodes = [("rendezvous", "learned_n25", True), ("particle_assignment", "learned_pa_n25", False)]
    factory = LabelledPolicies(settings.checkpoints)
    figures, outcomes = [], {}
    for task, name, deterministic in episodes:
        env = make_env(task, num_agents=size[task], batch_size=[1], seed=settings.seed, expert_labels=False,
                       **factory.observation(name))
        torch.manual_seed(settings.seed)
        result = run_episodes(env, factory(name, env), record=True, deterministic=deterministic,
                              max_steps=size["max_steps"])
        path = save_animation(result.frames, Path(out_dir) / NAME / f"{task}.gif", env=env, fps=8)
        figures.append(str(path.relative_to(out_dir)))
        outcomes[task] = {"policy": name, "agents": size[task], "sampled": not deterministic,
                          "time": result.times[0].item(), "frames": len(result.frames)}
    return {"title": TITLE, "seed": settings.seed, "outcomes": outcomes, "figures": figures,
            "wall_s": time.perf_counter() - t0}


def markdown(data: dict) -> str:
    parts = []
    for (task, o), figure in zip(data["outcomes"].items(), data["figures"]):
        outcome = f"goal at t = {o['time']:.0f}" if o["time"] == o["time"] else f"goal not reached in {o['frames'] - 1} steps"
        parts.append(f"{task}, {o['policy']}{' (sampled)' if o['sampled'] else ''}, K = {o['agents']}, "
                     f"seed {data['seed']}: {outcome}.\n\n![{task}]({figure})")
    return "\n\n".join(parts) + "\n"


def claims(data: dict) -> list[dict]:
    return []
