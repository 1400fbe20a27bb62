"""Agent dynamics: waypoint PD controller, force limit, potential field, double integrator.

All functions are pure and batched over leading dimensions; vectors are ``[..., 2]``.
"""

from __future__ import annotations

import torch

from swarm_rl.core.geometry import pairwise_offsets, safe_norm
from swarm_rl.core.cells import ALL_PAIRS_BELOW, radius_pairs


def pd_control(offset: torch.Tensor, velocity: torch.Tensor, *, kp: float, kd: float) -> torch.Tensor:
    """``u = kp (w - s) - kd v`` where ``offset = w - s`` is the waypoint relative to the agent."""
    return kp * offset - kd * velocity


def clip_norm(vectors: torch.Tensor, max_norm: float) -> torch.Tensor:
    """Scale every vector whose norm exceeds ``max_norm`` back onto the limit."""
    norm = safe_norm(vectors).unsqueeze(-1)
    scale = torch.where(norm > max_norm, max_norm / norm.clamp_min(max_norm), 1.0)
    return vectors * scale


def repulsion(positions: torch.Tensor, *, safety_radius: float, gain: float, sparse: bool | None = None) -> torch.Tensor:
    """Potential-field collision avoidance: a linear spring pushing apart closer agents.

    The force on ``i`` from every ``j`` with ``d_ij < safety_radius`` is
    ``gain * (1 - d_ij / safety_radius) * (s_i - s_j) / d_ij``: bounded by ``gain`` and zero at
    the radius. Coincident agents exert no force on each other (no direction exists).
    ``sparse`` finds the close pairs with a cell list instead of the ``K x K`` offsets (same
    pairs, same order, same forces); ``None`` (default) does so from ``ALL_PAIRS_BELOW``
    pairs on (:mod:`swarm_rl.core.neighbours`), where the cell list is the faster.

    positions [*B, K, 2] -> [*B, K, 2]
    """
    if sparse is None:
        sparse = positions.numel() // 2 * positions.shape[-2] >= ALL_PAIRS_BELOW
    if sparse:
        pairs = radius_pairs(positions, radius=safety_radius)
        ex, ey, d2, row = pairs.dx, pairs.dy, pairs.sq, pairs.row
        active = (d2 < safety_radius * safety_radius) & (d2 > 0)
        ex, ey, row = ex[active], ey[active], row[active]
    else:
        dx, dy = pairwise_offsets(positions)  # [*B, K, K] s_j - s_i
        d2 = dx * dx + dy * dy
        active = (d2 < safety_radius * safety_radius) & (d2 > 0)
        edges = active.reshape(-1).nonzero().squeeze(-1)  # [E] flat (i, j) pairs, usually few
        ex, ey = dx.reshape(-1).index_select(0, edges), dy.reshape(-1).index_select(0, edges)
        row = edges.div(d2.shape[-1], rounding_mode="floor")
    distance = (ex * ex + ey * ey).sqrt()
    scale = gain * (safety_radius - distance) / (safety_radius * distance)  # per unit offset
    force = torch.zeros(positions.numel() // 2, 2, dtype=positions.dtype, device=positions.device)
    push = torch.stack([scale * ex, scale * ey], -1).neg()  # along s_i - s_j
    force.index_add_(0, row, push)
    return force.view(positions.shape)


def double_integrator(
    position: torch.Tensor, velocity: torch.Tensor, force: torch.Tensor, *, dt: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """Semi-implicit Euler of unit-mass double integrators: ``v += dt u; s += dt v``."""
    velocity = velocity + dt * force
    return position + dt * velocity, velocity
