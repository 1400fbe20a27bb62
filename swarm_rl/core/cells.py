"""The pairs of points within a radius in ``O(pairs)``: a cell list.

Every point is filed under its cell of a uniform grid of side ``radius`` (one sort), and
every origin compares itself only with the points of its own and the 8 surrounding cells,
so a pair within ``radius`` is never missed and the work is proportional to the pairs
found. The distances and the test are the same element-wise operations as the dense
path's (:mod:`swarm_rl.core.geometry`), so both give bit-identical pairs; the pairs come
sorted by ``(origin, point)``, the dense path's order. Small sets skip the grid and test
every pair. :mod:`swarm_rl.core.neighbours` turns the pairs into neighbour lists.
"""

from __future__ import annotations

from typing import NamedTuple

import torch

from swarm_rl.core.geometry import pairwise_offsets, visibility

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
        if exclude_self:  # two strips per origin
            origin = (strip >> 1).add_(a)
        else:
            origin = torch.arange(a, b, device=o.device, dtype=index_type).repeat_interleave(per_origin[a:b])
        dx = px.index_select(0, seen).sub_(ox.index_select(0, origin))
        dy = py.index_select(0, seen).sub_(oy.index_select(0, origin))
        kept = (dx * dx + dy * dy <= radius * radius).nonzero().squeeze(-1)
        pieces.append((origin_order.index_select(0, origin.index_select(0, kept)),
                       point_order.index_select(0, seen.index_select(0, kept)),
                       dx.index_select(0, kept), dy.index_select(0, kept)))
        a = b
    row, col, dx, dy = (torch.cat(parts) for parts in zip(*pieces))
    # the dense path's order, by (i, j): key (b K + i) M + j for the pair (b K + i, b M + j),
    # that is M (row - b) + col, with b (the swarm) looked up per row
    key_type = torch.int32 if len(per_origin) * m < 2**31 else torch.int64  # int32 sorts ~8x faster
    swarm = torch.arange(o.shape[0], device=o.device, dtype=key_type).repeat_interleave(k).index_select(0, row)
    row_k, col_k = row.to(key_type), col.to(key_type)
    key = (row_k - swarm) * m + col_k
    if exclude_self:  # both directions; -(x_j - x_i) is exactly x_i - x_j
        key = torch.cat([key, (col_k - swarm) * m + row_k])
        row, col, dx, dy = torch.cat([row, col]), torch.cat([col, row]), torch.cat([dx, -dx]), torch.cat([dy, -dy])
    rank = key.argsort()
    row, col, dx, dy = (t.index_select(0, rank) for t in (row, col, dx, dy))
    return Pairs(row, col, dx, dy, dx * dx + dy * dy)  # the squared distance as computed above, exactly


def cover_counts(pairs: Pairs, radius: float, num_points: int) -> torch.Tensor:
    """[num_points] int64: for each flat point index, how many origins of ``pairs`` lie
    closer than ``radius`` (the particle assignment's coverers of each target)."""
    close = pairs.col[pairs.sq < radius * radius]
    return torch.zeros(num_points, dtype=torch.int64, device=pairs.col.device).index_add_(
        0, close, torch.ones_like(close))


def within(pairs: Pairs, radius: float) -> Pairs:
    """The pairs at most ``radius`` apart (the dense visibility test, on an edge list)."""
    keep = pairs.sq <= radius * radius
    return pairs if bool(keep.all()) else Pairs(*(t[keep] for t in pairs))
