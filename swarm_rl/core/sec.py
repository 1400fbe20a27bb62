"""Exact smallest enclosing circle (SEC), batched and vectorised.

The algorithm is the support-set iteration of Elzinga and Hearn (1972): keep the <= 3
points that define the current circle, find the farthest point, and if it lies outside
replace the support by the defining points of the SEC of the support plus that point
(a brute force over at most 4 points). The radius grows strictly at every update, so the
iteration ends, and when no point lies outside, the circle is the SEC of all points. Every
set of the batch iterates in lock-step, so the cost per iteration is ``O(N)`` per set and
there is no Python loop over sets or points.

The iteration runs in float64 without gradients; the final circle is recomputed from the
support points with gradients, so the centre is differentiable in the points.
"""

from __future__ import annotations

import itertools

import torch

from swarm_rl.core.geometry import squared_norm

_RTOL = 1e-9
_ATOL = 1e-12


def _combinations(m: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Index triples of the candidate circles of ``m`` points.

    pairs (i <= j, as ``(i, j, j)``; ``i == j`` is the zero circle) and triples (i < j < k).
    """
    pairs = [(i, j, j) for i, j in itertools.combinations_with_replacement(range(m), 2)]
    triples = list(itertools.combinations(range(m), 3))
    return torch.tensor(pairs, device="cpu"), torch.tensor(triples, dtype=torch.long, device="cpu").reshape(-1, 3)


_CANDIDATES = {m: _combinations(m) for m in (3, 4)}


def _inside(d2: torch.Tensor, r2: torch.Tensor, atol: torch.Tensor) -> torch.Tensor:
    """The one containment test used everywhere, so the iteration cannot cycle."""
    return d2 <= r2 * (1 + _RTOL) + atol


def _diameter_circles(a: torch.Tensor, b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    centre = (a + b) / 2
    return centre, squared_norm(a - centre)


def _circumcircles(
    a: torch.Tensor, b: torch.Tensor, c: torch.Tensor, atol: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Circumcircles; collinear or repeated triples get an infinite radius (never chosen)."""
    b, c = b - a, c - a
    det = 2 * (b[..., 0] * c[..., 1] - b[..., 1] * c[..., 0])
    valid = det.abs() > atol
    det = torch.where(valid, det, 1.0)
    bb, cc = squared_norm(b), squared_norm(c)
    ux = (c[..., 1] * bb - b[..., 1] * cc) / det
    uy = (b[..., 0] * cc - c[..., 0] * bb) / det
    u = torch.stack([ux, uy], dim=-1)
    r2 = torch.where(valid, squared_norm(u), torch.inf)
    return a + u, r2


def _sec_of_few(points: torch.Tensor, atol: torch.Tensor):
    """Brute-force SEC of ``m`` in {3, 4} points (repeats allowed).

    points [S, m, 2] -> centre [S, 2], r2 [S], support [S, 3] (indices into the m points)
    """
    pairs, triples = (t.to(points.device) for t in _CANDIDATES[points.shape[-2]])
    centre_p, r2_p = _diameter_circles(points[:, pairs[:, 0]], points[:, pairs[:, 1]])
    centre_t, r2_t = _circumcircles(
        points[:, triples[:, 0]], points[:, triples[:, 1]], points[:, triples[:, 2]],
        atol.unsqueeze(-1),
    )
    centres = torch.cat([centre_p, centre_t], dim=1)  # [S, C, 2]
    r2 = torch.cat([r2_p, r2_t], dim=1)  # [S, C]
    d2 = squared_norm(points.unsqueeze(1) - centres.unsqueeze(2))  # [S, C, m]
    encloses = _inside(d2, r2.unsqueeze(-1), atol[:, None, None]).all(-1)
    best = torch.where(encloses, r2, torch.inf).argmin(-1)  # [S]
    support = torch.cat([pairs, triples]).to(points.device)[best]
    rows = torch.arange(points.shape[0], device=points.device)
    return centres[rows, best], r2[rows, best], support


def smallest_enclosing_circle(
    points: torch.Tensor, mask: torch.Tensor | None = None, *, max_iterations: int | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Exact smallest circle enclosing each point set.

    Args:
        points: [*S, N, 2] point sets.
        mask: optional [*S, N] bool, ``False`` marks an absent point. Every set needs at
            least one present point.
        max_iterations: safety cap on the support-set iterations (default ``50 + 4 N``).

    Returns:
        ``(centre [*S, 2], radius [*S])`` in the dtype of ``points``.
    """
    if points.ndim < 2 or points.shape[-1] != 2:
        raise ValueError(f"points must have shape [..., N, 2], got {tuple(points.shape)}")
    batch_shape, n = points.shape[:-2], points.shape[-2]
    if n == 0:
        raise ValueError("points must hold at least one point per set (N = 0 given)")
    if not torch.isfinite(points).all():
        raise ValueError("points contains NaN or inf")
    x = points.reshape(-1, n, 2).double()
    present = (
        torch.ones(x.shape[:2], dtype=torch.bool, device=x.device)
        if mask is None
        else mask.reshape(-1, n).to(device=x.device, dtype=torch.bool)
    )
    if not present.any(-1).all():
        raise ValueError("mask leaves a point set with no present point")

    rows = torch.arange(x.shape[0], device=x.device)
    with torch.no_grad():
        xd = x.detach()
        px, py = xd[..., 0].contiguous(), xd[..., 1].contiguous()  # [S, N] each: fast distances

        def squared_distances(centre):  # [S, 2] -> [S, N]
            return (px - centre[:, :1]).square() + (py - centre[:, 1:]).square()

        first = present.long().argmax(-1)
        d2 = torch.where(present, squared_distances(xd[rows, first]), -torch.inf)
        second = d2.argmax(-1)
        atol = _ATOL * d2.amax(-1) + 1e-300  # relative to the set's squared extent
        support = torch.stack([first, second, second], dim=-1)  # [S, 3]
        centre, r2 = _diameter_circles(xd[rows, first], xd[rows, second])
        for _ in range(max_iterations or 50 + 4 * n):
            d2 = torch.where(present, squared_distances(centre), -torch.inf)
            far = d2.argmax(-1)
            outside = ~_inside(d2[rows, far], r2, atol)
            if not outside.any():
                break
            idx = torch.cat([support, far.unsqueeze(-1)], dim=-1)[outside]  # [S', 4]
            sub = outside.nonzero().squeeze(-1)
            c_new, r2_new, local = _sec_of_few(xd[sub.unsqueeze(-1), idx], atol[outside])
            centre[outside], r2[outside] = c_new, r2_new
            support[outside] = idx.gather(-1, local)

    if x.requires_grad:  # recompute the final circle from its support, with gradients
        centre, r2, _ = _sec_of_few(x[rows.unsqueeze(-1), support], atol)
    radius = torch.where(r2 > 0, torch.where(r2 > 0, r2, 1.0).sqrt(), 0.0)
    return (
        centre.reshape(*batch_shape, 2).to(points.dtype),
        radius.reshape(batch_shape).to(points.dtype),
    )
