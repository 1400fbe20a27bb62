"""The centralized critic of PPO fine-tuning: a value of the global state of the swarm.

It reads every agent's position and velocity (and, in particle assignment, every target),
so it exists only in training, where the global state is available; the policy that acts
stays distributed. Positions are taken relative to the swarm's centroid, so the value does
not depend on where the swarm is. The input size fixes ``K`` (the training swarm size).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.modules import MLP

from swarm_rl import keys


class CentralizedCritic(nn.Module):
    """``(positions, velocities[, targets]) [*B, K, 2] -> value [*B, 1]``.

    Keyword Args:
        num_agents: ``K``.
        with_targets: the state includes ``K`` targets (particle assignment).
        hidden: widths of the hidden layers.
    """

    def __init__(self, *, num_agents: int, with_targets: bool, hidden: Sequence[int] = (128, 128)):
        super().__init__()
        if num_agents < 1:
            raise ValueError(f"num_agents must be >= 1, got {num_agents}")
        self.num_agents, self.with_targets = num_agents, with_targets
        parts = 3 if with_targets else 2
        self.mlp = MLP(in_features=num_agents * 2 * parts, out_features=1, num_cells=list(hidden),
                       activation_class=nn.ReLU)

    def forward(self, positions: torch.Tensor, velocities: torch.Tensor, *targets: torch.Tensor) -> torch.Tensor:
        centre = positions.mean(-2, keepdim=True)  # [*B, 1, 2]
        parts = [positions - centre, velocities] + [t - centre for t in targets]
        return self.mlp(torch.cat(parts, dim=-1).flatten(-2))  # [*B, 1]


def make_critic(critic: CentralizedCritic) -> TensorDictModule:
    """Reads ``("state", ...)`` and writes ``"state_value"``."""
    in_keys = [keys.POSITIONS, keys.VELOCITIES] + ([keys.TARGETS] if critic.with_targets else [])
    return TensorDictModule(critic, in_keys=in_keys, out_keys=[keys.STATE_VALUE])
