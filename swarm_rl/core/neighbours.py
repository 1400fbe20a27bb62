"""Neighbourhoods of large swarms in ``O(K * degree)``: a cell list and neighbour lists.

The dense functions of :mod:`swarm_rl.core.geometry` build ``[*B, K, M]`` tensors, which
costs ``K^2`` memory and time. Here the visible pairs come from a uniform grid of cells of
side ``radius`` (a cell list): every point is filed under its cell (one sort), and every
origin compares itself only with the points of its own and the 8 surrounding cells, so a
pair within ``radius`` is never missed and the work is proportional to the pairs found.
The distances, the visibility test and the bin rule are the same element-wise operations
as the dense path's, so both give bit-identical results.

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

from swarm_rl.core.geometry import (edge_bins_and_counts, pairwise_offsets, pairwise_squared_distances, squared_norm,
                                    visibility)

CANDIDATE_CHUNK = 1 << 24  # candidate pairs examined at once (bounds the cell list's memory)
ALL_PAIRS_BELOW = 1 << 18  # fewer pairs (B K M) than this: test them all, faster than a cell list
_CELL_MARGIN = 1e-4  # cells a little wider than the radius: rounding never hides a pair


class Pairs(NamedTuple):
    """The pairs within a radius, sorted by ``(row, col)`` (the dense path's order)."""

    row: torch.Tensor  # [E] int64, flat (batch, origin) index
    col: torch.Tensor  # [E] int64, flat (batch, point) index
    dx: torch.Tensor  # [E] points[col] - origins[row], x component
    dy: torch.Tensor  # [E] y component
    sq: torch.Tensor  # [E] dx^2 + dy^2


class NeighbourView(NamedTuple):
    """What every origin sees of a point set, as neighbour lists (see :func:`neighbour_view`)."""

    neighbours: torch.Tensor  # [*B, K, D] int64, M at padding
    bins: torch.Tensor  # [*B, K, D] int64, P at padding
    counts: torch.Tensor  # [*B, K, G * P] float32
    pairs: Pairs  # the visible pairs as an edge list


def _empty_pairs(like: torch.Tensor) -> Pairs:
    index = torch.zeros(0, dtype=torch.int64, device=like.device)
    value = like.new_zeros(0)
    return Pairs(index, index, value, value, value)


def _cell_keys(o: torch.Tensor, p: torch.Tensor, cell: float) -> tuple[torch.Tensor, torch.Tensor, int, int]:
    """Cell key of every origin [nb, K] and point [nb, M], unique across swarms, the grid's
    row width and its number of cells; cell coordinates start at 1 and every row and column
    has an empty cell at both ends, so the 3 x 3 block never wraps."""
    low = torch.minimum(o.amin(1), p.amin(1)).unsqueeze(1)  # [nb, 1, 2]
    oc = ((o - low) / cell).floor().long() + 1  # [nb, K, 2]
    pc = ((p - low) / cell).floor().long() + 1  # [nb, M, 2]
    top = torch.maximum(oc.amax((0, 1)), pc.amax((0, 1)))
    width, height = int(top[0]) + 2, int(top[1]) + 2
    swarm = torch.arange(o.shape[0], device=o.device).unsqueeze(-1)  # [nb, 1]
    okey = (swarm * height + oc[..., 1]) * width + oc[..., 0]
    pkey = (swarm * height + pc[..., 1]) * width + pc[..., 0]
    return okey, pkey, width, o.shape[0] * height * width


def _strip_ranges(sorted_key: torch.Tensor, strips: torch.Tensor, num_cells: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Where the points of the cells ``strip - 1 .. strip + 1`` start in the sorted order,
    and how many there are: a table of every cell when the grid is small, else a search.

    sorted_key [N], strips [R, 3] -> start, count [R, 3]
    """
    if num_cells <= 8 * len(sorted_key) + 1024:
        end = torch.bincount(sorted_key, minlength=num_cells).cumsum(0)  # end of each cell
        end = torch.cat([end.new_zeros(1), end])  # end[c + 1] = end of cell c
        start = end.index_select(0, (strips - 1).reshape(-1)).view(strips.shape)
        return start, end.index_select(0, (strips + 2).reshape(-1)).view(strips.shape) - start
    start = torch.searchsorted(sorted_key, strips - 1)
    return start, torch.searchsorted(sorted_key, strips + 1, right=True) - start


def _all_pairs(o: torch.Tensor, p: torch.Tensor, radius: float, exclude_self: bool) -> Pairs:
    """:func:`radius_pairs` of small sets by testing every pair (already in (i, j) order)."""
    dx, dy = pairwise_offsets(o, p)  # [nb, K, M]
    sq = dx * dx + dy * dy
    visible = visibility(sq, radius, exclude_self=exclude_self)
    edges = visible.reshape(-1).nonzero().squeeze(-1)
    k, m = o.shape[1], p.shape[1]
    row = edges.div(m, rounding_mode="floor")
    col = row.div(k, rounding_mode="floor") * m + (edges - row * m)
    return Pairs(row, col, *(t.reshape(-1).index_select(0, edges) for t in (dx, dy, sq)))


def radius_pairs(origins: torch.Tensor, points: torch.Tensor | None = None, *, radius: float,
                 chunk: int = CANDIDATE_CHUNK, all_pairs_below: int | None = None) -> Pairs:
    """Every pair ``(i, j)`` with ``||points[j] - origins[i]||^2 <= radius^2`` by a cell list
    (or, for fewer than ``all_pairs_below`` pairs ``B K M``, default :data:`ALL_PAIRS_BELOW`,
    by testing them all).

    With ``points=None`` the pairs of the agents among themselves, ``j != i``.

    origins [*B, K, 2], points [*B, M, 2] -> :class:`Pairs` (flat indices, sorted)
    """
    exclude_self = points is None
    points = origins if points is None else points
    k, m = origins.shape[-2], points.shape[-2]
    o, p = origins.reshape(-1, k, 2), points.reshape(-1, m, 2)
    if o.shape[0] * k == 0 or m == 0:
        return _empty_pairs(origins)
    if o.shape[0] * k * m < (ALL_PAIRS_BELOW if all_pairs_below is None else all_pairs_below):
        return _all_pairs(o, p, radius, exclude_self)
    okey, pkey, width, num_cells = _cell_keys(o, p, radius * (1 + _CELL_MARGIN))
    point_key, point_order = pkey.reshape(-1).sort()  # points by cell: flat (batch, point) indices
    origin_key, origin_order = (point_key, point_order) if exclude_self else okey.reshape(-1).sort()
    # the rows of cells (x-1 .. x+1, y+dy) around each origin; among the agents themselves only
    # the half that follows it in the sorted order (each pair once, mirrored below)
    rows_of_cells = (0, 1) if exclude_self else (-1, 0, 1)
    strips = origin_key.unsqueeze(-1) + width * torch.tensor(rows_of_cells, device=o.device)  # [nb K, S]
    start, count = _strip_ranges(point_key, strips, num_cells)
    if exclude_self:  # its own row of cells: only the points after the origin itself
        own = torch.arange(len(origin_key), device=o.device)
        count[:, 0] -= own + 1 - start[:, 0]
        start[:, 0] = own + 1
    per_origin = count.sum(-1)
    cum = per_origin.cumsum(0)
    # coordinates in cell order: the candidates of an origin are a few contiguous runs
    ox, oy = (o[..., c].reshape(-1).index_select(0, origin_order) for c in (0, 1))
    px, py = (p[..., c].reshape(-1).index_select(0, point_order) for c in (0, 1))
    index_type = torch.int32 if len(px) < 2**31 and len(ox) < 2**31 else torch.int64
    pieces, a, n = [], 0, len(per_origin)
    while a < n:  # origins in blocks of about `chunk` candidate pairs
        base = int(cum[a - 1]) if a else 0
        b = max(int(torch.searchsorted(cum, base + chunk, right=True)), a + 1)
        c = count[a:b].reshape(-1)  # [R] candidates per strip
        shift = (start[a:b].reshape(-1) - (c.cumsum(0) - c)).to(index_type)  # strip's first point minus its offset
        strip = torch.arange(len(c), device=o.device, dtype=index_type).repeat_interleave(c)  # [C]
        seen = shift.index_select(0, strip).add_(torch.arange(len(strip), device=o.device, dtype=index_type))
        origin = torch.arange(a, b, device=o.device, dtype=index_type).repeat_interleave(per_origin[a:b])
        dx = px.index_select(0, seen).sub_(ox.index_select(0, origin))
        dy = py.index_select(0, seen).sub_(oy.index_select(0, origin))
        sq = dx * dx + dy * dy
        kept = (sq <= radius * radius).nonzero().squeeze(-1)
        pieces.append((origin_order.index_select(0, origin.index_select(0, kept)),
                       point_order.index_select(0, seen.index_select(0, kept)),
                       dx.index_select(0, kept), dy.index_select(0, kept), sq.index_select(0, kept)))
        a = b
    row, col, dx, dy, sq = (torch.cat(parts) for parts in zip(*pieces))
    if exclude_self:  # both directions; -(x_j - x_i) is exactly x_i - x_j
        row, col, dx, dy, sq = torch.cat([row, col]), torch.cat([col, row]), torch.cat([dx, -dx]), \
            torch.cat([dy, -dy]), torch.cat([sq, sq])
    local = col - row.div(k, rounding_mode="floor") * m  # j within its swarm
    key_type = torch.int32 if len(per_origin) * m < 2**31 else torch.int64  # int32 sorts ~8x faster
    rank = (row.to(key_type) * m + local.to(key_type)).argsort()  # the dense path's order: by (i, j)
    return Pairs(*(t.index_select(0, rank) for t in (row, col, dx, dy, sq)))


def cover_counts(pairs: Pairs, radius: float, num_points: int) -> torch.Tensor:
    """[num_points] int64: for each flat point index, how many origins of ``pairs`` lie
    closer than ``radius`` (the particle assignment's coverers of each target)."""
    close = pairs.col[pairs.sq < radius * radius]
    return torch.zeros(num_points, dtype=torch.int64, device=pairs.col.device).index_add_(
        0, close, torch.ones_like(close))


def within(pairs: Pairs, radius: float) -> Pairs:
    """The pairs at most ``radius`` apart (the dense visibility test, on an edge list)."""
    keep = pairs.sq <= radius * radius
    return Pairs(*(t[keep] for t in pairs))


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
    local = pairs.col - pairs.row.div(k, rounding_mode="floor") * m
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


def is_connected_pairs(pairs: Pairs, *, batch: tuple[int, ...], num_agents: int) -> torch.Tensor:
    """Whether each swarm's graph (the pairs' edges, undirected) is connected: connected
    components of the edge list (``scipy.sparse.csgraph``), ``O(K + E)``.

    -> [*batch] bool
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = math.prod(batch) * num_agents
    row, col = pairs.row.cpu().numpy(), pairs.col.cpu().numpy()
    graph = coo_matrix((np.ones(len(row), dtype=np.int8), (row, col)), shape=(n, n))
    _, labels = connected_components(graph, directed=True, connection="weak")
    labels = torch.from_numpy(labels).to(pairs.row.device).view(*batch, num_agents)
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
    if x.shape[0] * k * k < ALL_PAIRS_BELOW:  # small swarms: every pair, as the dense path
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
