"""Control laws as pure functions: positions in, discrete actions out.

Centralized experts read the global state; the distributed baselines read, for each
agent, only the relative positions of itself and the neighbours it sees.
"""

from __future__ import annotations

import torch

from swarm_rl.envs.geometry import nearest_action, relative_positions, safe_norm
from swarm_rl.experts.assignment import bottleneck_assignment
from swarm_rl.experts.sec import smallest_enclosing_circle


def rendezvous_expert(positions: torch.Tensor, centres: torch.Tensor) -> torch.Tensor:
    """Every agent heads for the centre of the SEC of the whole swarm.

    positions [*B, K, 2], centres [P, 2] -> [*B, K]
    """
    centre, _ = smallest_enclosing_circle(positions)  # [*B, 2]
    return nearest_action(centre.unsqueeze(-2) - positions, centres)


def assignment_expert(
    positions: torch.Tensor, targets: torch.Tensor, centres: torch.Tensor
) -> torch.Tensor:
    """Every agent heads for its target in the bottleneck (minimax distance) assignment.

    positions [*B, K, 2], targets [*B, K, 2], centres [P, 2] -> [*B, K]
    """
    cost = safe_norm(relative_positions(positions, targets))  # [*B, K, K]
    assigned = bottleneck_assignment(cost)  # [*B, K]
    goal = targets.gather(-2, assigned.unsqueeze(-1).expand(*assigned.shape, 2))
    return nearest_action(goal - positions, centres)


def _local_view(positions: torch.Tensor, adjacency: torch.Tensor):
    """What each agent sees: relative positions [*B, K, K, 2] and a mask of self + neighbours."""
    eye = torch.eye(adjacency.shape[-1], dtype=torch.bool, device=adjacency.device)
    return relative_positions(positions), adjacency | eye


def circumcenter_law(
    positions: torch.Tensor, adjacency: torch.Tensor, centres: torch.Tensor
) -> torch.Tensor:
    """Each agent heads for the SEC centre of itself and its visible neighbours.

    positions [*B, K, 2], adjacency [*B, K, K] bool, centres [P, 2] -> [*B, K]
    """
    relative, seen = _local_view(positions, adjacency)
    centre, _ = smallest_enclosing_circle(relative, seen)  # [*B, K, 2], agent frame
    return nearest_action(centre, centres)


def averaging_law(
    positions: torch.Tensor, adjacency: torch.Tensor, centres: torch.Tensor
) -> torch.Tensor:
    """Each agent heads for the mean position of itself and its visible neighbours.

    positions [*B, K, 2], adjacency [*B, K, K] bool, centres [P, 2] -> [*B, K]
    """
    relative, seen = _local_view(positions, adjacency)
    weights = seen.to(relative.dtype).unsqueeze(-1)
    mean = (relative * weights).sum(-2) / weights.sum(-2)
    return nearest_action(mean, centres)
