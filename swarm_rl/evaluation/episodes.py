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
    """

    times: torch.Tensor
    frames: list[TensorDict] = field(default_factory=list)

    @property
    def success(self) -> torch.Tensor:
        return ~self.times.isnan()


def _frame(td: TensorDict) -> TensorDict:
    return td.select(keys.STATE, keys.DIAMETER, keys.NUM_COVERED, keys.ADJACENCY, strict=False).clone()


@torch.no_grad()
def run_episodes(
    env, policy, *, max_steps: int | None = None, record: bool = False, deterministic: bool = True
) -> Episodes:
    """Reset ``env`` once and step all its swarms with ``policy`` until every one reached
    its goal or ``max_steps`` (default: the env's horizon) ran out. Episodes that are done
    keep being simulated (their time is already recorded); no automatic reset happens.
    Stochastic policies take their most likely action unless ``deterministic=False``.
    """
    exploration = ExplorationType.DETERMINISTIC if deterministic else ExplorationType.RANDOM
    with set_exploration_type(exploration):
        return _run(env, policy, max_steps=env.horizon if max_steps is None else max_steps, record=record)


def _run(env, policy, *, max_steps: int, record: bool) -> Episodes:
    td = env.reset()
    times = torch.full((env.batch_size[0],), torch.nan)
    frames = [_frame(td)] if record else []
    for t in range(1, max_steps + 1):
        td = env.step(policy(td))
        reached = td.get(("next", keys.TERMINATED)).reshape(-1).cpu() & times.isnan()
        times[reached] = float(t)
        td = step_mdp(td, keep_other=True)
        if record:
            frames.append(_frame(td))
        if not times.isnan().any():
            break
    return Episodes(times=times, frames=frames)
