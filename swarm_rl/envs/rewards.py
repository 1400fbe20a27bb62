"""Rewards of the two tasks as pure functions of consecutive states' metrics.

Every term is a team reward of shape [n, 1] (the environments copy it to every agent).
The default weights give the original reward, -1 per step until the goal; the other
terms are for reward-based fine-tuning (PPO):

- ``step_penalty``: ``-w`` for a step after which the goal does not hold yet.
- ``diameter_shaping`` (rendezvous): ``w (D_t - D_{t+1})``, the decrease of the swarm
  diameter (potential-based shaping with the potential ``-w D``).
- ``cover_reward`` (particle assignment): ``w`` per newly covered target (``-w`` per target
  that lost its cover).
- ``collision_penalty`` (particle assignment): ``-w`` per pair of agents closer than
  ``collision_radius`` after the step.
"""

from __future__ import annotations

import torch

from swarm_rl.core.geometry import pairwise_squared_distances


def step_penalty(terminated: torch.Tensor, weight: float) -> torch.Tensor:
    """terminated [n, 1] bool -> [n, 1]: ``-weight`` where the goal does not hold, else 0."""
    return torch.where(terminated, 0.0, -weight)


def diameter_decrease(previous: torch.Tensor, current: torch.Tensor, weight: float) -> torch.Tensor:
    """previous, current [n, 1] diameters -> [n, 1] ``weight * (previous - current)``."""
    return weight * (previous - current)


def newly_covered(previous: torch.Tensor, current: torch.Tensor, weight: float) -> torch.Tensor:
    """previous, current [n, 1] numbers of covered targets -> [n, 1] ``weight * change``."""
    return weight * (current - previous).to(torch.float32)


def collision_pairs(positions: torch.Tensor, radius: float) -> torch.Tensor:
    """positions [n, K, 2] -> [n, 1] number of unordered pairs ``i != j`` closer than ``radius``."""
    k = positions.shape[-2]
    close = pairwise_squared_distances(positions) < radius * radius  # [n, K, K]
    close = close & ~torch.eye(k, dtype=torch.bool, device=positions.device)
    return close.flatten(-2).sum(-1, keepdim=True) // 2


def rendezvous_reward(
    *, terminated: torch.Tensor, previous_diameter: torch.Tensor, diameter: torch.Tensor,
    step_weight: float, shaping_weight: float,
) -> torch.Tensor:
    """[n, 1] step penalty plus diameter shaping (each term skipped at weight 0)."""
    reward = step_penalty(terminated, step_weight)
    if shaping_weight:
        reward = reward + diameter_decrease(previous_diameter, diameter, shaping_weight)
    return reward


def assignment_reward(
    *, terminated: torch.Tensor, previous_covered: torch.Tensor, covered: torch.Tensor,
    positions: torch.Tensor, step_weight: float, cover_weight: float, collision_weight: float,
    collision_radius: float,
) -> torch.Tensor:
    """[n, 1] step penalty, newly covered targets and collisions (each skipped at weight 0)."""
    reward = step_penalty(terminated, step_weight)
    if cover_weight:
        reward = reward + newly_covered(previous_covered, covered, cover_weight)
    if collision_weight:
        reward = reward - collision_weight * collision_pairs(positions, collision_radius).to(torch.float32)
    return reward
