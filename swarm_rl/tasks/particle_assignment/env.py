"""Particle assignment with limited visibility (paper section 5.2)."""

from __future__ import annotations

import math

import torch
from tensordict import TensorDict
from torchrl.data import Categorical, Unbounded

from swarm_rl import keys
from swarm_rl.envs._base import SwarmEnv
from swarm_rl.envs.checks import non_negative, positive
from swarm_rl.core.dynamics import pd_control, repulsion
from swarm_rl.core.geometry import edge_bins_and_counts
from swarm_rl.core.cells import cover_counts, radius_pairs, within
from swarm_rl.core.neighbours import is_connected_pairs
from swarm_rl.envs.rewards import assignment_reward
from swarm_rl.envs.starts import sample_disc
from swarm_rl.tasks.particle_assignment.blocks import TARGET_BLOCKS, target_blocks
from swarm_rl.tasks.particle_assignment.laws import warm_assignment_expert


class ParticleAssignmentEnv(SwarmEnv):
    """``K >= 1`` agents must cover ``K`` targets: the episode terminates when every target
    has an agent closer than ``eps`` (``t_PA`` is the step at which that first happens).

    Observation of agent ``i`` (``3P`` counts): visible agents, visible covered targets and
    visible uncovered targets in each of its ``P`` bins. Agents repel each other inside
    ``safety_radius`` (potential field on top of the PD controller). Agents and targets are
    drawn from two discs of the same radius, the targets' centred ``target_offset`` disc
    radii away in a random direction; a start needs both visibility graphs connected, at
    least one agent seeing a target, and some target uncovered.

    Its own optional blocks (``observe``, :mod:`~swarm_rl.tasks.particle_assignment.blocks`):
    ``target_ranges`` (per bin, how far the nearest uncovered target is) and
    ``kept_targets`` (per bin, the targets the agent covers with no other agent closer).

    Reward (team, every agent gets it): ``-step_penalty`` per step until every target is
    covered, ``cover_reward`` per newly covered target and ``-collision_penalty`` per pair
    of agents closer than ``collision_radius`` (:func:`swarm_rl.envs.rewards.assignment_reward`).

    Keyword Args:
        eps: cover radius (default 0.35, above the radius within which the nearest action
            to a target is "hold", so an agent that stops at its target covers it).
        safety_radius: range of the repulsive potential field (default 0.15).
        repulsion_gain: largest repulsive force (default 3.0).
        target_offset: distance between the two discs' centres, in disc radii (default 1.0).
        cover_reward: reward per newly covered target (default 0).
        collision_penalty: penalty per pair of agents closer than ``collision_radius`` (default 0).
        collision_radius: distance below which two agents count as colliding (default 0.1).
        **kwargs: see :class:`~swarm_rl.envs._base.SwarmEnv`.
    """

    task = "particle_assignment"
    min_agents = 1
    task_blocks = TARGET_BLOCKS

    def __init__(
        self,
        *,
        num_agents: int,
        eps: float = 0.35,
        safety_radius: float = 0.15,
        repulsion_gain: float = 3.0,
        target_offset: float = 1.0,
        cover_reward: float = 0.0,
        collision_penalty: float = 0.0,
        collision_radius: float = 0.1,
        **kwargs,
    ):
        self.eps = positive("eps", eps)
        self.safety_radius = positive("safety_radius", safety_radius)
        self.repulsion_gain = positive("repulsion_gain", repulsion_gain)
        if not (isinstance(target_offset, (int, float)) and target_offset >= 0):
            raise ValueError(f"target_offset must be a number >= 0, got {target_offset!r}")
        self.target_offset = float(target_offset)
        self.cover_reward = non_negative("cover_reward", cover_reward)
        self.collision_penalty = non_negative("collision_penalty", collision_penalty)
        self.collision_radius = positive("collision_radius", collision_radius)
        super().__init__(num_agents=num_agents, **kwargs)

    def _state_specs(self) -> dict:
        return {**super()._state_specs(), "targets": Unbounded(shape=(self.num_agents, 2), dtype=torch.float32)}

    def _observation_dim(self) -> int:
        return 3 * self.num_bins

    def _extra_specs(self) -> dict:
        return {"num_covered": Unbounded(shape=(1,), dtype=torch.int64)}

    def _sample_states(self, n: int) -> TensorDict:
        k, radius = self.num_agents, self.swarm_radius
        positions = sample_disc((n, k), radius, self.rng, self.rng.device)
        angle = 2 * math.pi * torch.rand(n, 1, generator=self.rng, device=self.rng.device)
        shift = self.target_offset * radius * torch.cat([angle.cos(), angle.sin()], dim=-1)
        targets = sample_disc((n, k), radius, self.rng, self.rng.device) + shift.unsqueeze(-2)
        return TensorDict(
            {"positions": positions, "velocities": torch.zeros_like(positions), "targets": targets},
            batch_size=[n],
            device=self.device,
        )

    def _acceptable(self, state, obs) -> torch.Tensor:
        targets = state["targets"]
        pairs = radius_pairs(targets, radius=self.d_lim)
        targets_connected = is_connected_pairs(pairs, batch=tuple(targets.shape[:-2]), num_agents=self.num_agents)
        sees_target = obs["observation"][..., self.num_bins :].sum((-2, -1)) > 0
        return self._connected(obs) & targets_connected & sees_target & ~obs["goal"]

    def _features(self, state: TensorDict, agents, failed: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """The neighbour counts, then the covered and the uncovered targets per bin, from the
        agent-target pairs within ``max(d_lim, eps)`` (a cell list: no ``K x M`` tensor)."""
        positions, targets = state["positions"], state["targets"]
        geometry = {"r_in": self.r_in, "num_sectors": self.num_sectors}
        near = radius_pairs(positions, targets, radius=max(self.d_lim, self.eps))
        n, k = positions.shape[0], self.num_agents
        covered = (cover_counts(near, self.eps, n * k) > 0).view(n, k)  # [B, M]
        seen = within(near, self.d_lim)
        _, counts = edge_bins_and_counts(seen.dx, seen.dy, seen.row, seen.col, num_rows=n * k, **geometry,
                                         groups=(~covered).long(), num_groups=2)
        return {
            "observation": torch.cat([agents.counts, counts.view(n, k, -1)], dim=-1),
            "num_covered": covered.sum(-1, keepdim=True),
            "goal": covered.all(-1),
        }

    def _task_blocks(self, state: TensorDict, names: tuple[str, ...]) -> dict[str, torch.Tensor]:
        if not names:
            return {}
        positions, targets = state["positions"], state["targets"]
        n, k = positions.shape[0], self.num_agents
        near = radius_pairs(positions, targets, radius=max(self.d_lim, self.eps))
        made = target_blocks(near, num_agents=n * k, num_targets=n * k, eps=self.eps, d_lim=self.d_lim,
                             r_in=self.r_in, num_sectors=self.num_sectors)
        return {name: made[name].view(n, k, -1) for name in names}

    def _control(self, state: TensorDict, offsets: torch.Tensor) -> torch.Tensor:
        pd = pd_control(offsets, state["velocities"], kp=self.kp, kd=self.kd)
        return pd + repulsion(
            state["positions"], safety_radius=self.safety_radius, gain=self.repulsion_gain
        )

    def _reward(self, state, obs, terminated, previous) -> torch.Tensor:
        covered = obs["num_covered"]
        return assignment_reward(
            terminated=terminated, covered=covered,
            previous_covered=covered if previous is None else previous["num_covered"],
            positions=state["positions"], step_weight=self.step_penalty, cover_weight=self.cover_reward,
            collision_weight=self.collision_penalty, collision_radius=self.collision_radius,
        )

    def _expert_entries(self, state: TensorDict, failed: torch.Tensor | None, previous: TensorDict | None,
                        graph: torch.Tensor) -> dict:
        """The bottleneck expert's label, warm-started from the plan (assignment and target
        prices) in ``previous``; a reset starts cold (``-1`` is no plan)."""
        k = self.num_agents
        if previous is None:
            plan = torch.full((len(state), k), -1, dtype=torch.int64, device=self.device)
            prices = torch.zeros(len(state), k, device=self.device)
        else:
            plan, prices = previous[keys.EXPERT_TARGET], previous[keys.EXPERT_PRICES]
        label, plan, prices = warm_assignment_expert(
            state["positions"], state["targets"], self.action_centres, previous=plan, prices=prices
        )
        return {keys.EXPERT_ACTION: label, keys.EXPERT_TARGET: plan, keys.EXPERT_PRICES: prices}

    def _expert_plan_specs(self) -> dict:
        k = self.num_agents
        return {keys.EXPERT_TARGET: Categorical(k, shape=(k,), dtype=torch.int64),
                keys.EXPERT_PRICES: Unbounded(shape=(k,), dtype=torch.float32)}
