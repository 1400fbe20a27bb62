"""Which actions keep every visibility link: the maths of the connectivity shield.

A learned rendezvous policy that splits the swarm can never recover (the parts do not see
each other). The shield (:class:`swarm_rl.deploy.ConnectivityShield`) replaces, per agent
and step, an action that could break a link by the best action that cannot, using only what
the agent senses about its visible neighbours: their relative positions and velocities.

Why it works (double integrators driven by the package's waypoint PD controller). Let
``g = 1 - kd dt``. An agent that takes "hold" from state ``(s, v)`` on follows the straight
path to its *braking point* ``b = s + g v / kd`` and never leaves it: "hold" does not move
``b``. For agents ``i, j`` call the link *protected* when ``|s_i - s_j| <= d`` and
``|b_i - b_j| <= d`` (``d = d_lim``). Agent ``i`` may take action ``a`` only if, for every
protected link, its next position stays within ``d / 2`` of the midpoint of the two agents'
next positions under "hold", and its next braking point within ``d / 2`` of the midpoint
of their braking points (Ando et al.'s circumcenter constraint, applied to both). Both
ends of a protected link then end the step within ``d`` of each other in position and in
braking point, so the link stays protected; "hold" always satisfies every constraint
(the next positions under "hold" are convex combinations of the positions and the braking
points, both within ``d``). Every link present at a start from rest is protected, so the
start's visibility graph stays connected at every step, whatever the policy wants.

Every test is computed in the frame of the agent that decides, from the neighbour's
relative position: the swarm's batched filter (:func:`link_keeping_actions`) and one
robot's (:func:`agent_link_keeping_actions`) do the same arithmetic and agree exactly.

What it does not model: forces other than the PD controller (the particle assignment's
repulsion: there the shield is a best effort), failed agents' frozen motion, and sensing
noise.
"""

from __future__ import annotations

import torch

from swarm_rl.core.dynamics import clip_norm, double_integrator, pd_control
from swarm_rl.core.geometry import safe_norm, squared_norm
from swarm_rl.core.neighbours import list_pairs


def braking_points(positions: torch.Tensor, velocities: torch.Tensor, *, dt: float, kd: float) -> torch.Tensor:
    """Where each agent comes to rest if it holds from now on: ``s + (1 - kd dt) v / kd``
    (exact while the hold force ``-kd v`` lies within the force limit, ``kd |v| <= u_max``,
    which holds at every speed the waypoint controller reaches when ``kp max|c| <= u_max``)."""
    return positions + velocities * ((1.0 - kd * dt) / kd)


def graph_pairs(graph: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The visible pairs of a batch of swarms as flat ``(batch * K + i, batch * K + j)``
    indices, from either graph layout: an adjacency [*B, K, K] bool or neighbour lists
    [*B, K, D] int64 padded with ``K`` (:mod:`swarm_rl.core.neighbours`)."""
    if graph.dtype != torch.bool:
        return list_pairs(graph)  # lists never hold the agent itself
    k = graph.shape[-2]
    n, i, j = graph.reshape(-1, k, graph.shape[-1]).nonzero(as_tuple=True)
    row, col = n * k + i, n * k + j
    keep = i != j  # an adjacency may mark the agent itself
    return (row, col) if bool(keep.all()) else (row[keep], col[keep])


def _hold_motion(velocity: torch.Tensor, *, dt: float, kp: float, kd: float, u_max: float):
    """Displacements from an agent's own position under "hold", velocity [*N, 2] -> its next
    position [*N, 2] and its braking point now [*N, 2] (all a neighbour's motion that a
    link's test needs)."""
    zero = torch.zeros_like(velocity)
    s_hold, _ = double_integrator(zero, velocity, clip_norm(pd_control(zero, velocity, kp=kp, kd=kd), u_max), dt=dt)
    return s_hold, braking_points(zero, velocity, dt=dt, kd=kd)


def _motion(velocity: torch.Tensor, centres: torch.Tensor, *, dt: float, kp: float, kd: float, u_max: float):
    """Displacements from an agent's own position, velocity [*N, 2] -> under each action
    (next position [*N, P, 2], next braking point [*N, P, 2]) and :func:`_hold_motion`."""
    zero = torch.zeros_like(velocity)
    force = clip_norm(pd_control(centres, velocity.unsqueeze(-2), kp=kp, kd=kd), u_max)  # [*N, P, 2]
    s1, v1 = double_integrator(zero.unsqueeze(-2), velocity.unsqueeze(-2), force, dt=dt)
    return s1, braking_points(s1, v1, dt=dt, kd=kd), *_hold_motion(velocity, dt=dt, kp=kp, kd=kd, u_max=u_max)


def _protected(b0, b_j: torch.Tensor, d_lim: float) -> torch.Tensor:
    """Whether each link is protected [*E]: the agent's braking point ``b0`` and its
    neighbour's ``b_j`` (in the agent's frame) lie within ``d_lim``."""
    return squared_norm(b0 - b_j) <= d_lim * d_lim


def _link_reach(own, s_hold_j: torch.Tensor, b_j: torch.Tensor, offset: torch.Tensor) -> torch.Tensor:
    """For links from an agent (``own``: :func:`_motion` of it, broadcast to the links) to
    neighbours at ``offset`` [*E, 2], whose next position under "hold" is ``s_hold_j`` (from
    the neighbour's own position) and whose braking point is ``b_j`` (in the agent's frame): the
    squared distance [*E, P] from each action's next position and next braking point to the
    link's two midpoints, the larger of the two. The action keeps the link where its square
    root is at most ``d_lim / 2`` (:func:`_allowed`)."""
    s1, b1, s_hold, b0 = own
    mid_s = 0.5 * (s_hold + (offset + s_hold_j))  # [*E, 2]
    mid_b = 0.5 * (b0 + b_j)
    return torch.maximum(squared_norm(s1 - mid_s.unsqueeze(-2)), squared_norm(b1 - mid_b.unsqueeze(-2)))


def _allowed(worst: torch.Tensor, centres: torch.Tensor, d_lim: float, tol: float) -> torch.Tensor:
    """The actions whose largest link reach ``worst`` [*N, P] (0 without protected links)
    stays within ``d_lim / 2`` (to ``tol``), and "hold" always. The square root of the
    largest squared reach is the largest reach, bit for bit (the root is monotone)."""
    return (worst.sqrt() - 0.5 * d_lim <= tol) | (safe_norm(centres) == 0)


def link_keeping_actions(
    positions: torch.Tensor,
    velocities: torch.Tensor,
    graph: torch.Tensor,
    centres: torch.Tensor,
    *,
    d_lim: float,
    dt: float,
    kp: float,
    kd: float,
    u_max: float,
    tol: float = 1e-6,
) -> torch.Tensor:
    """[*B, K, P] bool: the actions with which no agent can break a protected link
    (module docstring). "Hold" (the zero action centre) is always allowed.

    positions, velocities [*B, K, 2]; graph: who sees whom, an adjacency [*B, K, K] bool or
    neighbour lists [*B, K, D] (:func:`graph_pairs`); centres [P, 2] the waypoint offsets of
    the actions. Work and memory grow with the number of visible pairs, not ``K^2``.
    """
    batch, k, p = positions.shape[:-2], positions.shape[-2], centres.shape[0]
    s = positions.reshape(-1, 2)
    offsets = centres.to(s.dtype).to(s.device)
    s1, b1, s_hold, b0 = _motion(velocities.reshape(-1, 2), offsets, dt=dt, kp=kp, kd=kd, u_max=u_max)
    i, j = graph_pairs(graph)
    offset = s.index_select(0, j) - s.index_select(0, i)
    b_j = offset + b0.index_select(0, j)
    keep = _protected(b0.index_select(0, i), b_j, d_lim).nonzero().squeeze(-1)  # only protected links constrain
    i, j, offset, b_j = (t.index_select(0, keep) for t in (i, j, offset, b_j))
    reach = _link_reach([m.index_select(0, i) for m in (s1, b1, s_hold, b0)], s_hold.index_select(0, j), b_j,
                        offset)  # [E, P]
    worst = torch.zeros(s.shape[0], p, dtype=s.dtype, device=s.device)
    worst.scatter_reduce_(0, i.unsqueeze(-1).expand_as(reach), reach, "amax")
    return _allowed(worst, offsets, d_lim, tol).reshape(*batch, k, p)


def agent_link_keeping_actions(
    velocity: torch.Tensor,
    offsets: torch.Tensor,
    velocities: torch.Tensor,
    seen: torch.Tensor,
    centres: torch.Tensor,
    *,
    d_lim: float,
    dt: float,
    kp: float,
    kd: float,
    u_max: float,
    tol: float = 1e-6,
) -> torch.Tensor:
    """:func:`link_keeping_actions` of one agent from what it senses: [*N, P] bool.

    velocity [*N, 2] its own; offsets [*N, D, 2] its neighbours' positions relative to it,
    velocities [*N, D, 2] theirs, seen [*N, D] bool which of the ``D`` rows are visible
    neighbours (padding rows are ignored); centres [P, 2]. No shape depends on the data, so
    the function exports as a fixed program (:mod:`swarm_rl.export`).
    """
    centres = centres.to(velocity)
    s1, b1, s_hold, b0 = _motion(velocity, centres, dt=dt, kp=kp, kd=kd, u_max=u_max)
    s_hold_j, b0_j = _hold_motion(velocities, dt=dt, kp=kp, kd=kd, u_max=u_max)
    b_j = offsets + b0_j
    own = (s1.unsqueeze(-3), b1.unsqueeze(-3), s_hold.unsqueeze(-2), b0.unsqueeze(-2))  # one row per link
    keep = seen & _protected(own[3], b_j, d_lim)  # [*N, D]
    reach = _link_reach(own, s_hold_j, b_j, offsets).masked_fill(~keep.unsqueeze(-1), 0.0)  # [*N, D, P]
    none = reach.new_zeros((*reach.shape[:-2], 1, reach.shape[-1]))  # D = 0: nothing to keep
    worst = torch.cat([none, reach], dim=-2).amax(-2)  # [*N, P]
    return _allowed(worst, centres, d_lim, tol)


def nearest_allowed(action: torch.Tensor, allowed: torch.Tensor, centres: torch.Tensor) -> torch.Tensor:
    """``action`` [*B, K] where ``allowed`` [*B, K, P] permits it, else the allowed action
    whose waypoint (``centres`` [P, 2]) lies nearest its own: how the shield filters a
    control law, and how shielded expert labels are made."""
    ok = allowed.gather(-1, action.unsqueeze(-1)).squeeze(-1)
    score = -squared_norm(centres.unsqueeze(0) - centres[action].unsqueeze(-2))  # [*B, K, P]
    replacement = score.masked_fill(~allowed, -torch.inf).argmax(-1)
    return torch.where(ok, action, replacement)
