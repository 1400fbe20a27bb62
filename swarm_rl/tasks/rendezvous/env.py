"""Rendezvous with limited visibility (paper section 5.1)."""

from __future__ import annotations

import torch
from tensordict import TensorDict
from torchrl.data import Unbounded

from swarm_rl.envs._base import SwarmEnv
from swarm_rl.envs.checks import non_negative
from swarm_rl.core.neighbours import diameter_sparse
from swarm_rl.envs.rewards import rendezvous_reward
from swarm_rl.envs.starts import check_patch_of, check_start, join_stragglers, sample_swarm
from swarm_rl.tasks.rendezvous.laws import EXPERT


class RendezvousEnv(SwarmEnv):
    """``K >= 2`` agents must gather: the episode terminates when the swarm diameter is
    at most ``eps`` (``t_RV`` is the step at which that first happens).

    Observation of agent ``i``: the number of visible neighbours in each of its ``P`` bins.
    Initial states are drawn from a start family (default: uniform in a disc; same density
    for every ``K``, :mod:`swarm_rl.envs.starts`), with a connected visibility graph and a
    diameter above ``eps``; others are resampled.

    Failed agents (see :class:`~swarm_rl.transforms.AgentFailure`) are left out of the
    diameter and of the expert's circle.

    Reward (team, every agent gets it): ``-step_penalty`` per step until rendezvous plus
    ``diameter_shaping`` times the decrease of the diameter over the step
    (:func:`swarm_rl.envs.rewards.rendezvous_reward`).

    Keyword Args:
        eps: rendezvous tolerance on the diameter (default 0.7).
        start: the family of initial shapes, one of
            :data:`~swarm_rl.envs.starts.START_OPTIONS` (default ``"disc"``, the paper's
            uniform disc; ``"mixed"`` draws a family per swarm), all at the disc's density.
        patch_of: ``0`` (default) starts the swarm as a ``start`` of ``K`` agents; ``M > K``
            starts it as a random connected patch of a ``start`` of ``M`` agents (same
            density): ``K`` agents placed as part of a larger swarm.
        diameter_shaping: weight of the diameter decrease in the reward (default 0).
        **kwargs: see :class:`~swarm_rl.envs._base.SwarmEnv`.
    """

    task = "rendezvous"
    min_agents = 2
    supports_failures = True  # failed agents leave the diameter and the SEC

    def __init__(self, *, num_agents: int, eps: float = 0.7, diameter_shaping: float = 0.0,
                 start: str = "disc", patch_of: int = 0, **kwargs):
        if not (isinstance(eps, (int, float)) and eps > 0):
            raise ValueError(f"eps must be a positive number, got {eps!r}")
        self.eps = float(eps)
        self.start = check_start(start)
        self.patch_of = check_patch_of(patch_of, num_agents)
        self.diameter_shaping = non_negative("diameter_shaping", diameter_shaping)
        super().__init__(num_agents=num_agents, **kwargs)

    def _extra_specs(self) -> dict:
        return {"diameter": Unbounded(shape=(1,), dtype=torch.float32)}

    def _sample_states(self, n: int) -> TensorDict:
        positions = sample_swarm(self.start, n, self.num_agents, patch_of=self.patch_of,
                                 radius_for=self.disc_radius_for, d_lim=self.d_lim,
                                 generator=self.rng, device=self.rng.device)
        return TensorDict(
            {"positions": positions, "velocities": torch.zeros_like(positions)},
            batch_size=[n],
            device=self.device,
        )

    def _acceptable(self, state, obs) -> torch.Tensor:
        return self._connected(obs) & ~obs["goal"]

    def _joined(self, state: TensorDict) -> TensorDict:
        state["positions"] = join_stragglers(state["positions"], self.d_lim)
        return state

    def _features(self, state: TensorDict, agents, failed: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """The neighbour counts, and the diameter of the agents still working (the rim's
        pairs, :func:`~swarm_rl.core.neighbours.diameter_sparse`: no ``K x K`` tensor)."""
        diameter = diameter_sparse(state["positions"], None if failed is None else ~failed)  # [B]
        return {
            "observation": agents.counts,  # [B, K, P]
            "diameter": diameter.unsqueeze(-1),
            "goal": diameter <= self.eps,
        }

    def _reward(self, state, obs, terminated, previous) -> torch.Tensor:
        diameter = obs["diameter"]
        return rendezvous_reward(
            terminated=terminated, diameter=diameter,
            previous_diameter=diameter if previous is None else previous["diameter"],
            step_weight=self.step_penalty, shaping_weight=self.diameter_shaping,
        )

    def _expert(self, state: TensorDict, failed: torch.Tensor | None = None) -> torch.Tensor:
        return EXPERT.law(state["positions"], self.action_centres, failed=failed)  # the record's expert
