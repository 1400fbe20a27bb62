"""Neighbourhoods of large swarms in ``O(K * degree)``: neighbour lists.

The dense functions of :mod:`swarm_rl.core.geometry` build ``[*B, K, M]`` tensors, which
costs ``K^2`` memory and time. Here the visible pairs come from a cell list
(:mod:`swarm_rl.core.cells`) and the bin rule is the dense path's, element by element, so
both layouts give bit-identical results.

The graph of a swarm then travels as a fixed-width **neighbour list** (the "sparse layout"):

    neighbours      [*B, K, D] int64  the neighbours j of agent i, ascending, padded with K
    neighbour_bins  [*B, K, D] int64  the bin of neighbours[..., i, d] in i's view, P at padding

with ``D`` the largest degree in the batch (at least 1), so ``D`` changes from step to step.
A swarm that has met is a complete graph (``D = K - 1``): the cost of this layout grows back
to the dense one as a rendezvous closes in.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import torch

from swarm_rl.core import cells
from swarm_rl.core.cells import Pairs, radius_pairs
from swarm_rl.core.geometry import edge_bins_and_counts, pairwise_squared_distances, squared_norm


class NeighbourView(NamedTuple):
    """What every origin sees of a point set, as neighbour lists (see :func:`neighbour_view`)."""

    neighbours: torch.Tensor  # [*B, K, D] int64, M at padding
    bins: torch.Tensor  # [*B, K, D] int64, P at padding
    counts: torch.Tensor  # [*B, K, G * P] float32
    pairs: Pairs  # the visible pairs as an edge list


def to_lists(row: torch.Tensor, values: list[torch.Tensor], fills: list[int], *, num_rows: int) -> list[torch.Tensor]:
    """Edge values grouped by their (sorted) ``row`` into fixed-width lists.

    row [E] sorted, each of ``values`` [E] -> each [num_rows, D], ``fills`` at padding;
    ``D`` is the largest row size (at least 1).
    """
    degree = torch.bincount(row, minlength=num_rows)
    width = max(int(degree.max()) if num_rows else 0, 1)
    slot = torch.arange(len(row), device=row.device) - (degree.cumsum(0) - degree).index_select(0, row)
    flat = row * width + slot
    out = []
    for value, fill in zip(values, fills):
        lists = torch.full((num_rows * width,), fill, dtype=value.dtype, device=row.device)
        out.append(lists.index_copy_(0, flat, value).view(num_rows, width))
    return out


def neighbour_view(
    origins: torch.Tensor,
    points: torch.Tensor | None = None,
    *,
    d_lim: float,
    r_in: float,
    num_sectors: int,
    pairs: Pairs | None = None,
    groups: torch.Tensor | None = None,
    num_groups: int = 1,
) -> NeighbourView:
    """:func:`~swarm_rl.core.geometry.visible_bins` in the sparse layout.

    ``pairs``: the visible pairs if already known (``radius_pairs(..., radius=d_lim)``).

    origins [*B, K, 2], points [*B, M, 2] -> :class:`NeighbourView`
    """
    if pairs is None:
        pairs = radius_pairs(origins, points, radius=d_lim)
    batch, k = origins.shape[:-2], origins.shape[-2]
    m = k if points is None else points.shape[-2]
    num_rows = math.prod(batch) * k
    bins, counts = edge_bins_and_counts(
        pairs.dx, pairs.dy, pairs.row, pairs.col, num_rows=num_rows, r_in=r_in,
        num_sectors=num_sectors, groups=groups, num_groups=num_groups,
    )
    swarm_start = torch.arange(math.prod(batch), device=origins.device).mul_(m).repeat_interleave(k)
    local = pairs.col - swarm_start.index_select(0, pairs.row)  # j within its swarm
    index, list_bins = to_lists(pairs.row, [local, bins], [m, 1 + num_sectors], num_rows=num_rows)
    shape = (*batch, k, index.shape[-1])
    return NeighbourView(index.view(shape), list_bins.view(shape), counts.view(*batch, k, -1), pairs)


def list_adjacency(neighbours: torch.Tensor) -> torch.Tensor:
    """The dense adjacency of a neighbour list (for tests and small swarms).

    neighbours [*B, K, D] (padding K) -> [*B, K, K] bool
    """
    k = neighbours.shape[-2]
    dense = torch.zeros(*neighbours.shape[:-1], k + 1, dtype=torch.bool, device=neighbours.device)
    return dense.scatter_(-1, neighbours, True)[..., :k]


def component_labels(pairs: Pairs, *, batch: tuple[int, ...], num_agents: int) -> torch.Tensor:
    """The connected component of every agent in its swarm's graph (the pairs' edges,
    undirected; ``scipy.sparse.csgraph``, ``O(K + E)``): labels unique across the batch.

    -> [*batch, K] int64
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = math.prod(batch) * num_agents
    row, col = pairs.row.cpu().numpy(), pairs.col.cpu().numpy()
    graph = coo_matrix((np.ones(len(row), dtype=np.int8), (row, col)), shape=(n, n))
    _, labels = connected_components(graph, directed=True, connection="weak")
    return torch.from_numpy(labels).to(pairs.row.device).view(*batch, num_agents)


def is_connected_pairs(pairs: Pairs, *, batch: tuple[int, ...], num_agents: int) -> torch.Tensor:
    """Whether each swarm's graph (the pairs' edges, undirected) is connected
    (:func:`component_labels`). -> [*batch] bool"""
    labels = component_labels(pairs, batch=batch, num_agents=num_agents)
    return (labels == labels[..., :1]).all(-1)


_DIRECTIONS = 8  # extreme points of the diameter's lower bound


def diameter_sparse(positions: torch.Tensor, working: torch.Tensor | None = None) -> torch.Tensor:
    """Largest distance between two (working) agents without the ``K x K`` matrix.

    Both ends of the farthest pair lie far from the centroid ``c``: with a lower bound
    ``L`` on the diameter (the extreme points in a few directions) and ``r_i = |s_i - c|``,
    ``|s_i - s_j| <= r_i + r_j`` keeps only agents with ``r_i >= L - max r``; their pairwise
    distances (the dense path's formula) hold the maximum. A disc start keeps a thin rim.

    positions [*B, K, 2], working [*B, K] bool -> [*B]
    """
    batch, k = positions.shape[:-2], positions.shape[-2]
    x = positions.reshape(-1, k, 2)
    w = torch.ones(x.shape[:2], dtype=torch.bool, device=x.device) if working is None else working.reshape(-1, k)
    if x.shape[0] * k * k < cells.ALL_PAIRS_BELOW:  # small swarms: every pair, as the dense path
        sq = torch.where(w.unsqueeze(-1) & w.unsqueeze(-2), pairwise_squared_distances(x), 0.0)
        return sq.flatten(-2).amax(-1).sqrt().view(batch)
    weight = w.to(x.dtype).unsqueeze(-1)
    centre = (x * weight).sum(1, keepdim=True) / weight.sum(1, keepdim=True).clamp_min(1)
    r = torch.where(w, squared_norm(x - centre).sqrt(), -torch.inf)  # [nb, K]
    angles = torch.arange(_DIRECTIONS, dtype=x.dtype, device=x.device) * (2 * math.pi / _DIRECTIONS)
    projection = x @ torch.stack([angles.cos(), angles.sin()])  # [nb, K, directions]
    extreme = torch.where(w.unsqueeze(-1), projection, -torch.inf).argmax(1)  # [nb, directions]
    ends = x.gather(1, extreme.unsqueeze(-1).expand(-1, -1, 2))
    lower = pairwise_squared_distances(ends).flatten(-2).amax(-1).sqrt()  # [nb]
    r_max = r.amax(-1)
    candidate = w & (r >= (lower - r_max - 1e-4 * (1 + r_max)).unsqueeze(-1))
    c = max(int(candidate.sum(-1).max()), 1)
    idx = torch.where(candidate, r, -torch.inf).topk(c, dim=-1).indices  # [nb, c]
    sub, keep = x.gather(1, idx.unsqueeze(-1).expand(-1, -1, 2)), candidate.gather(1, idx)
    sq = pairwise_squared_distances(sub)
    sq = torch.where(keep.unsqueeze(-1) & keep.unsqueeze(-2), sq, 0.0)
    return sq.flatten(-2).amax(-1).sqrt().view(batch)


def list_pairs(neighbours: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The edge list of neighbour lists: flat (batch, i) and flat (batch, j) indices.

    neighbours [*B, K, D] (padding K) -> row, col [E]
    """
    k, width = neighbours.shape[-2], neighbours.shape[-1]
    flat = neighbours.reshape(-1)
    entries = (flat < k).nonzero().squeeze(-1)
    row = entries.div(width, rounding_mode="floor")
    col = row.div(k, rounding_mode="floor") * k + flat.index_select(0, entries)
    return row, col


def is_connected_lists(neighbours: torch.Tensor) -> torch.Tensor:
    """:func:`is_connected_pairs` of neighbour lists [*B, K, D] -> [*B] bool."""
    row, col = list_pairs(neighbours)
    empty = row.new_zeros(0, dtype=torch.float32)
    return is_connected_pairs(Pairs(row, col, empty, empty, empty), batch=tuple(neighbours.shape[:-2]),
                              num_agents=neighbours.shape[-2])


def widen_lists(neighbours: torch.Tensor, bins: torch.Tensor, *, width: int, num_agents: int,
                num_bins: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Neighbour lists and their bins padded (with ``K`` and ``P``) to ``width`` entries."""
    extra = width - neighbours.shape[-1]
    if extra <= 0:
        return neighbours, bins
    pad = (0, extra)
    return (torch.nn.functional.pad(neighbours, pad, value=num_agents),
            torch.nn.functional.pad(bins, pad, value=num_bins))
