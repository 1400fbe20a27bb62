"""What one agent sees, for the distributed laws: the relative positions (and any other
per-agent values) of itself and the neighbours of its graph, on either layout.

The tasks' own laws (experts, baselines, guard laws) live in their homes under
:mod:`swarm_rl.tasks`; a distributed law reads the other agents only through these views.
"""

from __future__ import annotations

import torch

from swarm_rl.core.geometry import relative_positions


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


def _filed(neighbours: torch.Tensor):
    """Neighbour lists [*B, K, D] -> the sort of [neighbours, self] [*B, K, D + 1]: its
    ``values`` are each agent filed among its neighbours, ascending (padding ``K`` last),
    its ``indices`` where each list entry (the agent itself last) went."""
    k = neighbours.shape[-2]
    own = torch.arange(k, device=neighbours.device).expand(*neighbours.shape[:-1]).unsqueeze(-1)
    return torch.cat([neighbours, own], dim=-1).sort(-1)


def _seen_indices(neighbours: torch.Tensor) -> torch.Tensor:
    """Neighbour lists [*B, K, D] -> [*B, K, D + 1]: each agent filed among its neighbours."""
    return _filed(neighbours).values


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


def delivered_links(channel, graph: torch.Tensor) -> torch.Tensor | None:
    """One round of messages between neighbours through ``channel`` (a
    :class:`~swarm_rl.modules.channel.MessageChannel`), in :func:`local_view`'s order: [*B,
    K, N] bool, ``True`` where agent ``i`` hears the agent in that slot (an agent always
    hears itself); ``None``: every message arrives."""
    if graph.dtype == torch.bool:
        return channel.delivered(graph, None)
    links = channel.delivered(graph, None, neighbours=graph)  # [*B, K, D] per listed neighbour
    if links is None:
        return None
    order = _filed(graph).indices  # where _seen_indices files each entry
    return torch.cat([links, links.new_ones(*links.shape[:-1], 1)], dim=-1).gather(-1, order)
