"""Run a batch of episodes to their goal and record what happened."""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

from swarm_rl import keys


@dataclass
class Episodes:
    """Outcome of ``B`` episodes run side by side from one reset.

    Attributes:
        times: [B] float, the first step at which the goal held (``t_RV`` or ``t_PA``);
            NaN for an episode that never reached it within the horizon.
        frames: one TensorDict of the global state (and metrics) per step, step 0 first;
            empty unless recording was asked for.
        goal: [T, B] bool, whether the goal held after each step (row 0: the reset), and
        centroids: [T, B, 2], the swarms' mean positions; ``None`` unless a hold window
            was asked for (:func:`swarm_rl.evaluation.hold.hold_outcome` reads them).
    """

    times: torch.Tensor
    frames: list[TensorDict] = field(default_factory=list)
    goal: torch.Tensor | None = None
    centroids: torch.Tensor | None = None

    @property
    def success(self) -> torch.Tensor:
        return ~self.times.isnan()


def _frame(td: TensorDict) -> TensorDict:
    metrics = [key for key in td.keys() if key not in (keys.AGENTS, "next")]  # the state and the task's metrics
    return td.select(*metrics, keys.ADJACENCY, strict=False).clone()


@torch.no_grad()
def run_episodes(
    env, policy, *, max_steps: int | None = None, record: bool = False, deterministic: bool = True,
    hold_steps: int = 0,
) -> Episodes:
    """Reset ``env`` once and step all its swarms with ``policy`` until every one reached
    its goal or ``max_steps`` (default: the env's horizon) ran out. Episodes that are done
    keep being simulated (their time is already recorded); no automatic reset happens.
    Stochastic policies take their most likely action unless ``deterministic=False``.

    With ``hold_steps > 0`` every episode that reached its goal is simulated ``hold_steps``
    steps further (past ``max_steps`` if need be: the env's truncation flag stops nothing
    here), and the goal flags and centroids of every step are kept. Goal times still count
    only up to ``max_steps``, so they are those of ``hold_steps = 0``.
    """
    if not isinstance(hold_steps, int) or hold_steps < 0:
        raise ValueError(f"hold_steps must be an integer >= 0, got {hold_steps!r}")
    exploration = ExplorationType.DETERMINISTIC if deterministic else ExplorationType.RANDOM
    with set_exploration_type(exploration):
        return _run(env, policy, max_steps=env.horizon if max_steps is None else max_steps, record=record,
                    hold_steps=hold_steps)


def _run(env, policy, *, max_steps: int, record: bool, hold_steps: int) -> Episodes:
    td = env.reset()
    times = torch.full((env.batch_size[0],), torch.nan, device="cpu")  # kept on the CPU, as are goal, centroids
    frames = [_frame(td)] if record else []
    goal, centroids = [], []  # per step, kept only for a hold window
    if hold_steps:
        goal.append(td.get(keys.TERMINATED).reshape(-1).cpu())
        centroids.append(td.get(keys.POSITIONS).mean(-2).cpu())
    for t in range(1, max_steps + hold_steps + 1):
        td = env.step(policy(td))
        terminated = td.get(("next", keys.TERMINATED)).reshape(-1).cpu()
        if t <= max_steps:
            times[terminated & times.isnan()] = float(t)
        if hold_steps:
            goal.append(terminated)
            centroids.append(td.get(("next", *keys.POSITIONS)).mean(-2).cpu())
        td = step_mdp(td, keep_other=True)
        if record:
            frames.append(_frame(td))
        waiting = (times.isnan() & (t < max_steps)) | (times + hold_steps > t)  # [B]
        if not waiting.any():
            break
    if not hold_steps:
        return Episodes(times=times, frames=frames)
    return Episodes(times=times, frames=frames, goal=torch.stack(goal), centroids=torch.stack(centroids))
