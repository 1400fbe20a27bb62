"""Agent dynamics: waypoint PD controller, force limit, potential field, double integrator.

All functions are pure and batched over leading dimensions; vectors are ``[..., 2]``.
"""

from __future__ import annotations

import torch

from swarm_rl.envs.geometry import relative_positions, safe_norm


def pd_control(offset: torch.Tensor, velocity: torch.Tensor, *, kp: float, kd: float) -> torch.Tensor:
    """``u = kp (w - s) - kd v`` where ``offset = w - s`` is the waypoint relative to the agent."""
    return kp * offset - kd * velocity


def clip_norm(vectors: torch.Tensor, max_norm: float) -> torch.Tensor:
    """Scale every vector whose norm exceeds ``max_norm`` back onto the limit."""
    norm = safe_norm(vectors).unsqueeze(-1)
    scale = torch.where(norm > max_norm, max_norm / norm.clamp_min(max_norm), 1.0)
    return vectors * scale


def repulsion(positions: torch.Tensor, *, safety_radius: float, gain: float) -> torch.Tensor:
    """Potential-field collision avoidance: a linear spring pushing apart closer agents.

    The force on ``i`` from every ``j`` with ``d_ij < safety_radius`` is
    ``gain * (1 - d_ij / safety_radius) * (s_i - s_j) / d_ij``: bounded by ``gain`` and zero at
    the radius. Coincident agents exert no force on each other (no direction exists).

    positions [*B, K, 2] -> [*B, K, 2]
    """
    away = -relative_positions(positions)  # [*B, K, K, 2] s_i - s_j
    distance = safe_norm(away)  # [*B, K, K]
    active = (distance > 0) & (distance < safety_radius)
    magnitude = torch.where(active, gain * (1 - distance / safety_radius), 0.0)
    unit = away / torch.where(active, distance, 1.0).unsqueeze(-1)
    return (magnitude.unsqueeze(-1) * unit).sum(-2)


def double_integrator(
    position: torch.Tensor, velocity: torch.Tensor, force: torch.Tensor, *, dt: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """Semi-implicit Euler of unit-mass double integrators: ``v += dt u; s += dt v``."""
    velocity = velocity + dt * force
    return position + dt * velocity, velocity
