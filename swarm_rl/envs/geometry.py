"""Pure, batched geometry of a swarm: visibility graph, radial neighbour bins, actions.

Every function takes tensors with arbitrary leading batch dimensions ``*B`` and is free of
Python loops over agents. Shapes use ``K`` for agents, ``M`` for other points (targets) and
``P = 1 + num_sectors`` for bins: bin 0 is the inner disc ``r < r_in``, bins ``1..S`` are the
sectors of the ring ``r_in <= r <= d_lim``, sector ``k`` centred on the angle
``(k - 1) * 2 pi / S``. A point exactly at the agent's position falls in bin 0 by rule.
"""

from __future__ import annotations

import math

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


def squared_norm(vectors: torch.Tensor) -> torch.Tensor:
    """[..., 2] -> [...]"""
    return vectors.square().sum(-1)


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
        eye = torch.eye(visible.shape[-1], dtype=torch.bool, device=visible.device)
        visible = visible & ~eye
    return visible


def radial_bins(
    relative: torch.Tensor,
    *,
    r_in: float,
    num_sectors: int,
    squared_distances: torch.Tensor | None = None,
) -> torch.Tensor:
    """Bin of every relative vector, ignoring the visibility limit.

    relative [*B, K, M, 2] (and its squared norms [*B, K, M], if already computed)
    -> [*B, K, M] int64 in ``0 .. P-1``
    """
    if squared_distances is None:
        squared_distances = squared_norm(relative)
    inner = squared_distances < r_in * r_in
    angle = torch.atan2(relative[..., 1], relative[..., 0])  # atan2(0, 0) = 0, no NaN
    width = 2 * math.pi / num_sectors
    sector = torch.floor(angle / width + 0.5).long().remainder(num_sectors)
    return torch.where(inner, 0, sector + 1)


def masked_bins(bins: torch.Tensor, visible: torch.Tensor, num_bins: int) -> torch.Tensor:
    """Bins of visible points, ``num_bins`` (one past the last bin) for the rest."""
    return torch.where(visible, bins, num_bins)


def bin_counts(neighbour_bins: torch.Tensor, num_bins: int) -> torch.Tensor:
    """How many visible points fall in each bin.

    neighbour_bins [*B, K, M] with values in ``0 .. num_bins`` -> [*B, K, num_bins] float32
    """
    shape = (*neighbour_bins.shape[:-1], num_bins + 1)
    counts = torch.zeros(shape, dtype=torch.float32, device=neighbour_bins.device)
    ones = torch.ones(neighbour_bins.shape, dtype=torch.float32, device=neighbour_bins.device)
    return counts.scatter_add_(-1, neighbour_bins, ones)[..., :num_bins]


def action_centres(*, r_in: float, d_lim: float, num_sectors: int) -> torch.Tensor:
    """Waypoint offset of every action: bin 0 holds, sector ``k`` moves to its centre.

    -> [P, 2] float32, sector centres at radius ``(r_in + d_lim) / 2``
    """
    angles = torch.arange(num_sectors, dtype=torch.float64) * (2 * math.pi / num_sectors)
    radius = (r_in + d_lim) / 2
    ring = radius * torch.stack([angles.cos(), angles.sin()], dim=-1)
    return torch.cat([torch.zeros(1, 2, dtype=torch.float64), ring]).float()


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
