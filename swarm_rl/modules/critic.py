"""The centralized critic of PPO fine-tuning: a value of the global state of the swarm.

It reads the env's whole state (every agent's position and velocity; in particle
assignment every target; in guided navigation the goal and who knows it), so it exists only in training, where the global state is available; the policy that acts
stays distributed. Positions are taken relative to the swarm's centroid, so the value does
not depend on where the swarm is. The input size fixes ``K`` (the training swarm size).
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping, Sequence

import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.modules import MLP

from swarm_rl import keys


class CentralizedCritic(nn.Module):
    """``state entries [*B, *shape] -> value [*B, 1]``.

    The entries come in the order of ``inputs``, the first being the positions [*B, K, 2].
    Per-agent entries (``[K, d]``) are joined agent by agent, then the swarm's own entries
    (a goal [2], ...) follow, flattened; bool entries enter as 0/1.

    Keyword Args:
        inputs: ``{name: unbatched shape}`` of the state entries read, e.g. ``{"positions":
            (K, 2), "velocities": (K, 2)}``; ``K`` is the first one's first dimension.
        points: the entries that are positions, taken relative to the swarm's centroid.
        swarm: the entries that belong to the swarm, not to each agent (a goal [2]).
        hidden: widths of the hidden layers.
    """

    def __init__(self, *, inputs: Mapping[str, Sequence[int]], points: Collection[str] = ("positions",),
                 swarm: Collection[str] = (), hidden: Sequence[int] = (128, 128)):
        super().__init__()
        inputs = {name: tuple(shape) for name, shape in inputs.items()}
        if not inputs or len(next(iter(inputs.values()))) != 2 or next(iter(inputs.values()))[1] != 2:
            raise ValueError(f"inputs must start with the positions, shape (K, 2), got {inputs}")
        self.num_agents = next(iter(inputs.values()))[0]
        if self.num_agents < 1:
            raise ValueError(f"num_agents must be >= 1, got {self.num_agents}")
        self.inputs, self.points = inputs, tuple(points)
        unknown = set(swarm) - set(inputs)
        if unknown:
            raise ValueError(f"swarm entries {sorted(unknown)} are not among the inputs {list(inputs)}")
        for name, shape in inputs.items():
            if name not in swarm and (not shape or shape[0] != self.num_agents):
                raise ValueError(f"state entry {name!r} of shape {shape} is not per agent (K = {self.num_agents}); "
                                 "list it among the swarm entries")
        self.per_agent = tuple(name not in swarm for name in inputs)
        size = sum(math.prod(shape) for shape in inputs.values())
        self.mlp = MLP(in_features=size, out_features=1, num_cells=list(hidden), activation_class=nn.ReLU)

    def forward(self, *state: torch.Tensor) -> torch.Tensor:
        positions = state[0]
        centre = positions.mean(-2, keepdim=True)  # [*B, 1, 2]
        batch = positions.shape[:-2]
        agents, swarm = [], []
        for (name, shape), value, per_agent in zip(self.inputs.items(), state, self.per_agent):
            value = value.to(positions.dtype)
            if name in self.points:
                value = value - (centre if per_agent else centre.squeeze(-2))
            if per_agent:
                agents.append(value.reshape(*batch, self.num_agents, -1))  # [*B, K, d]
            else:
                swarm.append(value.reshape(*batch, -1))  # [*B, m]
        parts = [torch.cat(agents, dim=-1).flatten(-2), *swarm]  # [*B, K d], [*B, m] ...
        return self.mlp(torch.cat(parts, dim=-1))  # [*B, 1]


def state_inputs(env) -> dict[str, tuple[int, ...]]:
    """``{name: shape}`` of every entry of an env's ``"state"`` (what a critic of it reads)."""
    spec = env.full_observation_spec_unbatched[keys.STATE]
    return {name: tuple(spec[name].shape) for name in spec.keys()}


def make_critic(critic: CentralizedCritic) -> TensorDictModule:
    """Reads ``("state", ...)`` and writes ``"state_value"``."""
    in_keys = [(keys.STATE, name) for name in critic.inputs]
    return TensorDictModule(critic, in_keys=in_keys, out_keys=[keys.STATE_VALUE])
