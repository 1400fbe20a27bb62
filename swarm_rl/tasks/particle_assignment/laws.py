"""Particle assignment's expert as pure functions: every agent heads for its target in the
bottleneck (minimax distance) assignment, solved cold or warm-started."""

from __future__ import annotations

import torch

from swarm_rl import keys
from swarm_rl.core.assignment import bottleneck_assignment
from swarm_rl.core.assignment_warm import warm_bottleneck_assignment
from swarm_rl.core.geometry import nearest_action, relative_positions, safe_norm
from swarm_rl.tasks.base import LawSpec


def assignment_expert(
    positions: torch.Tensor, targets: torch.Tensor, centres: torch.Tensor
) -> torch.Tensor:
    """Every agent heads for its target in the bottleneck (minimax distance) assignment.

    positions [*B, K, 2], targets [*B, K, 2], centres [P, 2] -> [*B, K]
    """
    cost = safe_norm(relative_positions(positions, targets))  # [*B, K, K]
    return _towards(positions, targets, bottleneck_assignment(cost), centres)


def warm_assignment_expert(
    positions: torch.Tensor, targets: torch.Tensor, centres: torch.Tensor, *,
    previous: torch.Tensor, prices: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """:func:`assignment_expert` warm-started from the previous step's assignment and prices
    (:func:`~swarm_rl.core.assignment_warm.warm_bottleneck_assignment`; rows of
    ``previous`` that are not a permutation, e.g. ``-1`` after a reset, are solved cold).

    positions [*B, K, 2], targets [*B, K, 2], centres [P, 2], previous [*B, K], prices
    [*B, K] -> (actions [*B, K], assignment [*B, K], prices [*B, K]) for the next step.
    """
    cost = safe_norm(relative_positions(positions, targets))  # [*B, K, K]
    assigned, prices = warm_bottleneck_assignment(cost, previous, prices)  # [*B, K] each
    return _towards(positions, targets, assigned, centres), assigned, prices


def _towards(positions: torch.Tensor, targets: torch.Tensor, assigned: torch.Tensor, centres: torch.Tensor):
    """The action centre nearest to each agent's assigned target: [*B, K]."""
    goal = targets.gather(-2, assigned.unsqueeze(-1).expand(*assigned.shape, 2))
    return nearest_action(goal - positions, centres)


EXPERT = LawSpec(assignment_expert, (keys.POSITIONS, keys.TARGETS))  # the env labels with its warm start
