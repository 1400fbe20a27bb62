"""Pure, batched geometry of a swarm: visibility graph, radial neighbour bins, actions.

Every function takes tensors with arbitrary leading batch dimensions ``*B`` and is free of
Python loops over agents. Shapes use ``K`` for agents, ``M`` for other points (targets) and
``P = 1 + num_sectors`` for bins: bin 0 is the inner disc ``r < r_in``, bins ``1..S`` are the
sectors of the ring ``r_in <= r <= d_lim``, sector ``k`` centred on the angle
``(k - 1) * 2 pi / S``. A point exactly at the agent's position falls in bin 0 by rule.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch


def num_bins(num_sectors: int) -> int:
    """``P``: the inner disc plus ``num_sectors`` ring sectors."""
    return 1 + num_sectors


def relative_positions(origins: torch.Tensor, points: torch.Tensor | None = None) -> torch.Tensor:
    """``rel[..., i, j] = points[j] - origins[i]``; ``points`` defaults to ``origins``.

    origins [*B, K, 2], points [*B, M, 2] -> [*B, K, M, 2]
    """
    points = origins if points is None else points
    return points.unsqueeze(-3) - origins.unsqueeze(-2)


def pairwise_offsets(origins: torch.Tensor, points: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Components of ``points[j] - origins[i]`` as two contiguous tensors (fast on CPU).

    origins [*B, K, 2], points [*B, M, 2] (default: origins) -> dx, dy [*B, K, M]
    """
    points = origins if points is None else points
    dx = points[..., 0].unsqueeze(-2) - origins[..., 0].unsqueeze(-1)
    dy = points[..., 1].unsqueeze(-2) - origins[..., 1].unsqueeze(-1)
    return dx, dy


def pairwise_squared_distances(origins: torch.Tensor, points: torch.Tensor | None = None) -> torch.Tensor:
    """``||points[j] - origins[i]||^2``: origins [*B, K, 2], points [*B, M, 2] -> [*B, K, M]"""
    dx, dy = pairwise_offsets(origins, points)
    return dx * dx + dy * dy


def squared_norm(vectors: torch.Tensor) -> torch.Tensor:
    """[..., 2] -> [...]: ``x^2 + y^2`` from the two components (a reduction over a last
    dimension of size 2 is several times slower on CPU; the sum is the same float)."""
    return vectors[..., 0].square() + vectors[..., 1].square()


def safe_norm(vectors: torch.Tensor) -> torch.Tensor:
    """Euclidean norm over the last dim with a zero (not NaN) gradient at the origin."""
    sq = squared_norm(vectors)
    positive = sq > 0
    return torch.where(positive, torch.where(positive, sq, 1.0).sqrt(), 0.0)


def visibility(squared_distances: torch.Tensor, d_lim: float, *, exclude_self: bool) -> torch.Tensor:
    """Boolean visibility ``||s_i - s_j|| <= d_lim``; drop the diagonal for agent-agent graphs.

    squared_distances [*B, K, M] -> [*B, K, M] bool
    """
    visible = squared_distances <= d_lim * d_lim
    if exclude_self:
        visible.diagonal(dim1=-2, dim2=-1).fill_(False)  # visible is a fresh tensor
    return visible


def _bin_index(dx: torch.Tensor, dy: torch.Tensor, sq: torch.Tensor, r_in: float, num_sectors: int) -> torch.Tensor:
    """The bin rule on components (any equal shapes): 0 inside ``r_in``, else 1 + sector."""
    turns = torch.atan2(dy, dx) * (num_sectors / (2 * math.pi)) + 0.5  # atan2(0, 0) = 0, no NaN
    turns = torch.where(turns < 0, turns + num_sectors, turns)  # in [0, num_sectors)
    sector = turns.long().clamp_(max=num_sectors - 1)  # clamp: angle = pi with one sector
    return torch.where(sq < r_in * r_in, 0, sector + 1)


def radial_bins(relative: torch.Tensor, *, r_in: float, num_sectors: int) -> torch.Tensor:
    """Bin of every relative vector, ignoring the visibility limit.

    relative [..., 2] -> [...] int64 in ``0 .. P-1``
    """
    dx, dy = relative[..., 0], relative[..., 1]
    return _bin_index(dx, dy, dx * dx + dy * dy, r_in, num_sectors)


class BinnedView(NamedTuple):
    """What every origin sees of a point set (see :func:`visible_bins`)."""

    squared_distances: torch.Tensor  # [*B, K, M]
    visible: torch.Tensor  # [*B, K, M] bool
    bins: torch.Tensor  # [*B, K, M] int64, P where not visible
    counts: torch.Tensor  # [*B, K, G * P] float32, visible points per (group, bin)


def visible_bins(
    origins: torch.Tensor,
    points: torch.Tensor | None = None,
    *,
    d_lim: float,
    r_in: float,
    num_sectors: int,
    squared_distances: torch.Tensor | None = None,
    groups: torch.Tensor | None = None,
    num_groups: int = 1,
) -> BinnedView:
    """Distances, visibility, bins and per-bin counts of ``points`` seen from every origin.

    With ``points=None`` this is the agents' own neighbour graph (``j != i``). Only the
    squared distances are dense; the bin rule runs on the visible pairs (an edge list),
    which is what makes large swarms cheap, and is scattered back to dense tensors.
    ``groups`` ([*B, M] int64 in ``0 .. num_groups-1``) splits the counts, group ``g``
    filling ``counts[..., g*P:(g+1)*P]``.

    origins [*B, K, 2], points [*B, M, 2] (squared_distances [*B, K, M] if already known)
    -> :class:`BinnedView`
    """
    exclude_self = points is None
    points = origins if points is None else points
    sq = pairwise_squared_distances(origins, points) if squared_distances is None else squared_distances
    visible = visibility(sq, d_lim, exclude_self=exclude_self)
    k, m, p = visible.shape[-2], visible.shape[-1], 1 + num_sectors
    edges = visible.reshape(-1).nonzero().squeeze(-1)  # [E] flat indices of visible pairs
    row = edges.div(m, rounding_mode="floor")  # flat (batch, origin) index
    col = row.div(k, rounding_mode="floor") * m + (edges - row * m)  # flat (batch, point) index
    seen, origin = points.reshape(-1, 2).index_select(0, col), origins.reshape(-1, 2).index_select(0, row)
    ex, ey = seen[:, 0] - origin[:, 0], seen[:, 1] - origin[:, 1]
    edge_bins, counts = edge_bins_and_counts(
        ex, ey, row, col, num_rows=visible[..., 0].numel(), r_in=r_in, num_sectors=num_sectors,
        groups=groups, num_groups=num_groups,
    )
    bins = torch.full(visible.shape, p, dtype=torch.int64, device=visible.device)
    bins.view(-1).index_copy_(0, edges, edge_bins)
    return BinnedView(sq, visible, bins, counts.view(*visible.shape[:-1], -1))


def edge_bins_and_counts(
    ex: torch.Tensor,
    ey: torch.Tensor,
    row: torch.Tensor,
    col: torch.Tensor,
    *,
    num_rows: int,
    r_in: float,
    num_sectors: int,
    groups: torch.Tensor | None = None,
    num_groups: int = 1,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The bin rule and the per-bin counts on an edge list of visible pairs.

    ``(ex, ey)`` [E] is the offset of the point ``col`` (flat ``(batch, point)`` index)
    seen from the origin ``row`` (flat ``(batch, origin)`` index, ``< num_rows``);
    ``groups`` [*B, M] splits the counts as in :func:`visible_bins`.

    -> bins [E] int64, counts [num_rows, num_groups * P] float32
    """
    p = 1 + num_sectors
    edge_bins = _bin_index(ex, ey, ex * ex + ey * ey, r_in, num_sectors)  # [E]
    channel = edge_bins if groups is None else edge_bins + p * groups.reshape(-1).index_select(0, col)
    width = num_groups * p
    counts = torch.bincount(row * width + channel, minlength=num_rows * width)
    return edge_bins, counts.to(torch.float32).view(num_rows, width)


def masked_bins(bins: torch.Tensor, visible: torch.Tensor, num_bins: int) -> torch.Tensor:
    """Bins of visible points, ``num_bins`` (one past the last bin) for the rest."""
    return torch.where(visible, bins, num_bins)


def bin_counts(neighbour_bins: torch.Tensor, num_bins: int) -> torch.Tensor:
    """How many visible points fall in each bin.

    neighbour_bins [*B, K, M] with values in ``0 .. num_bins`` -> [*B, K, num_bins] float32
    """
    shape = (*neighbour_bins.shape[:-1], num_bins + 1)
    counts = torch.zeros(shape, dtype=torch.float32, device=neighbour_bins.device)
    ones = torch.ones((), dtype=torch.float32, device=neighbour_bins.device).expand(neighbour_bins.shape)
    return counts.scatter_add_(-1, neighbour_bins, ones)[..., :num_bins]


def action_centres(*, r_in: float, d_lim: float, num_sectors: int, device: torch.device | str = "cpu") -> torch.Tensor:
    """Waypoint offset of every action: bin 0 holds, sector ``k`` moves to its centre.

    -> [P, 2] float32 on ``device``, sector centres at radius ``(r_in + d_lim) / 2``;
    computed on the CPU in float64, so every device gets the same centres bit for bit.
    """
    angles = torch.arange(num_sectors, dtype=torch.float64, device="cpu") * (2 * math.pi / num_sectors)
    radius = (r_in + d_lim) / 2
    ring = radius * torch.stack([angles.cos(), angles.sin()], dim=-1)
    return torch.cat([torch.zeros(1, 2, dtype=torch.float64, device="cpu"), ring]).float().to(device)


def nearest_action(offsets: torch.Tensor, centres: torch.Tensor) -> torch.Tensor:
    """Index of the action centre closest to each desired offset (ties: lowest index).

    offsets [..., 2], centres [P, 2] -> [...] int64
    """
    distances = squared_norm(offsets.unsqueeze(-2) - centres.to(offsets))
    return distances.argmin(-1)


def diameter(positions: torch.Tensor) -> torch.Tensor:
    """Largest pairwise distance in each swarm.

    positions [*B, K, 2] -> [*B]
    """
    sq = squared_norm(relative_positions(positions))
    return sq.flatten(-2).amax(-1).sqrt()


def farthest_pair(positions: torch.Tensor) -> torch.Tensor:
    """Indices of the two agents that define the diameter.

    positions [*B, K, 2] -> [*B, 2] int64
    """
    k = positions.shape[-2]
    flat = squared_norm(relative_positions(positions)).flatten(-2).argmax(-1)
    return torch.stack([flat // k, flat % k], dim=-1)


def is_connected(adjacency: torch.Tensor) -> torch.Tensor:
    """Whether each undirected graph is connected (label propagation from node 0).

    adjacency [*B, K, K] bool -> [*B] bool
    """
    reached = torch.zeros(adjacency.shape[:-1], dtype=torch.bool, device=adjacency.device)
    reached[..., 0] = True
    while True:
        grown = reached | (adjacency & reached.unsqueeze(-2)).any(-1)
        if torch.equal(grown, reached):
            return reached.all(-1)
        reached = grown
