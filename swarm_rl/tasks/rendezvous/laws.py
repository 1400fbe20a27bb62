"""Rendezvous's control laws as pure functions: the SEC expert (centralized) and the
distributed circumcenter and averaging laws of the literature."""

from __future__ import annotations

import torch

from swarm_rl import keys
from swarm_rl.core.geometry import nearest_action
from swarm_rl.core.sec import smallest_enclosing_circle
from swarm_rl.experts.laws import local_view
from swarm_rl.tasks.base import LawSpec


def rendezvous_expert(
    positions: torch.Tensor, centres: torch.Tensor, *, failed: torch.Tensor | None = None
) -> torch.Tensor:
    """Every agent heads for the centre of the SEC of the whole swarm (of its working
    agents when ``failed`` [*B, K] bool marks some; failed agents cannot move anyway).

    positions [*B, K, 2], centres [P, 2] -> [*B, K]
    """
    working = None if failed is None else ~failed
    if working is not None and not working.any(-1).all():
        raise ValueError("failed: every swarm needs at least one working agent")
    centre, _ = smallest_enclosing_circle(positions, working)  # [*B, 2]
    return nearest_action(centre.unsqueeze(-2) - positions, centres)


def circumcenter_law(
    positions: torch.Tensor,
    adjacency: torch.Tensor,
    centres: torch.Tensor,
    *,
    relative: torch.Tensor | None = None,
) -> torch.Tensor:
    """Each agent heads for the SEC centre of itself and its visible neighbours.

    positions [*B, K, 2], adjacency [*B, K, K] bool (or neighbour lists [*B, K, D] int64),
    centres [P, 2] -> [*B, K]; ``relative`` [*B, K, K, 2]: measured offsets of ``j`` from
    ``i`` to use instead of the exact ones (observation noise, dense adjacency only).
    """
    relative, seen = local_view(positions, adjacency, relative)
    centre, _ = smallest_enclosing_circle(relative, seen)  # [*B, K, 2], agent frame
    return nearest_action(centre, centres)


def averaging_law(
    positions: torch.Tensor,
    adjacency: torch.Tensor,
    centres: torch.Tensor,
    *,
    relative: torch.Tensor | None = None,
) -> torch.Tensor:
    """Each agent heads for the mean position of itself and its visible neighbours.

    positions [*B, K, 2], adjacency [*B, K, K] bool (or neighbour lists [*B, K, D] int64),
    centres [P, 2] -> [*B, K]; ``relative`` as in :func:`circumcenter_law`. The two layouts
    sum in a different order: their means agree to rounding.
    """
    relative, seen = local_view(positions, adjacency, relative)
    weights = seen.to(relative.dtype).unsqueeze(-1)
    mean = (relative * weights).sum(-2) / weights.sum(-2)
    return nearest_action(mean, centres)


EXPERT = LawSpec(rendezvous_expert, (keys.POSITIONS,), {"failed": keys.FAILED})  # the env's labels and the record's
