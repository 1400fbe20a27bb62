"""Control laws as pure functions: positions in, discrete actions out.

Centralized experts read the global state; the distributed baselines read, for each
agent, only the relative positions of itself and the neighbours it sees.
"""

from __future__ import annotations

import torch

from swarm_rl.core.geometry import nearest_action, relative_positions, safe_norm
from swarm_rl.core.assignment import bottleneck_assignment
from swarm_rl.core.assignment_warm import warm_bottleneck_assignment
from swarm_rl.core.sec import smallest_enclosing_circle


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


def local_view(positions: torch.Tensor, graph: torch.Tensor, relative: torch.Tensor | None):
    """What each agent sees: relative positions [*B, K, N, 2] (the measured ones when
    given, e.g. noisy) and a mask [*B, K, N] of self + neighbours.

    ``graph`` is the dense adjacency [*B, K, K] bool (then ``N = K``) or neighbour lists
    [*B, K, D] int64 padded with ``K`` (the sparse layout, :mod:`swarm_rl.core.neighbours`;
    then ``N = D + 1``: the agent itself filed among its neighbours in index order, so that
    both layouts present the same points in the same order)."""
    if graph.dtype != torch.bool:
        return _local_view_of_lists(positions, graph, relative)
    eye = torch.eye(graph.shape[-1], dtype=torch.bool, device=graph.device)
    if relative is None:
        relative = relative_positions(positions)
    else:  # an agent knows where it is itself
        relative = torch.where(eye.unsqueeze(-1), 0.0, relative)
    return relative, graph | eye


def _local_view_of_lists(positions: torch.Tensor, neighbours: torch.Tensor, relative: torch.Tensor | None):
    if relative is not None:
        raise ValueError("measured offsets (relative) need the dense adjacency, not neighbour lists")
    seen = _seen_indices(neighbours)  # [*B, K, D + 1]
    return _gather_seen(positions, seen) - positions.unsqueeze(-2), seen < positions.shape[-2]


def _seen_indices(neighbours: torch.Tensor) -> torch.Tensor:
    """Neighbour lists [*B, K, D] -> [*B, K, D + 1]: each agent filed among its neighbours,
    ascending (padding ``K`` last)."""
    k = neighbours.shape[-2]
    own = torch.arange(k, device=neighbours.device).expand(*neighbours.shape[:-1]).unsqueeze(-1)
    return torch.cat([neighbours, own], dim=-1).sort(-1).values


def _gather_seen(values: torch.Tensor, seen: torch.Tensor) -> torch.Tensor:
    """values [*B, K, C] of the agents at indices seen [*B, K, N] (``K``: zeros) -> [*B, K, N, C]."""
    padded = torch.cat([values, values.new_zeros(*values.shape[:-2], 1, values.shape[-1])], dim=-2)  # [*B, K + 1, C]
    flat = seen.flatten(-2)  # [*B, K N]
    return torch.stack([padded[..., c].gather(-1, flat).view(seen.shape) for c in range(values.shape[-1])], dim=-1)


def seen_values(values: torch.Tensor, graph: torch.Tensor) -> torch.Tensor:
    """A per-agent quantity (velocities, say) of self + neighbours, in :func:`local_view`'s
    order: values [*B, K, C], graph as there -> [*B, K, N, C] (mask: ``local_view``'s)."""
    if graph.dtype == torch.bool:
        return values.unsqueeze(-3).expand(*values.shape[:-2], values.shape[-2], *values.shape[-2:])
    return _gather_seen(values, _seen_indices(graph))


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
