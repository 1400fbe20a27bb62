"""Connectivity shield: a distributed filter that lets no visibility link break.

A learned rendezvous policy that splits the swarm can never recover (the parts do not see
each other). The shield replaces, per agent and step, an action that could break a link by
the best action that cannot, using only what the agent can sense about its visible
neighbours: their relative positions and velocities.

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

What it does not model: forces other than the PD controller (the particle assignment's
repulsion: there the shield is a best effort), failed agents' frozen motion, and sensing
noise.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import ExplorationType, exploration_type

from swarm_rl import keys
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
    keep = i != j
    return (n * k + i)[keep], (n * k + j)[keep]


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
    v = velocities.reshape(-1, 2)
    offsets = centres.to(s.dtype).to(s.device)

    force = clip_norm(pd_control(offsets, v.unsqueeze(-2), kp=kp, kd=kd), u_max)  # [N K, P, 2]
    s1, v1 = double_integrator(s.unsqueeze(-2), v.unsqueeze(-2), force, dt=dt)
    b1 = braking_points(s1, v1, dt=dt, kd=kd)
    hold = safe_norm(offsets) == 0  # [P]
    s_hold, _ = double_integrator(s, v, clip_norm(pd_control(torch.zeros_like(v), v, kp=kp, kd=kd), u_max), dt=dt)
    b0 = braking_points(s, v, dt=dt, kd=kd)

    # protected links: seen, and braking points within d_lim
    i, j = graph_pairs(graph)
    near = squared_norm(b0[i] - b0[j]) <= d_lim * d_lim
    i, j = i[near], j[near]

    half = 0.5 * d_lim
    mid_s = 0.5 * (s_hold[i] + s_hold[j])  # [E, 2]
    mid_b = 0.5 * (b0[i] + b0[j])
    excess = torch.maximum(
        safe_norm(s1[i] - mid_s.unsqueeze(-2)), safe_norm(b1[i] - mid_b.unsqueeze(-2))
    ) - half  # [E, P]
    worst = torch.full((s.shape[0], p), -torch.inf, dtype=s.dtype, device=s.device)
    worst.scatter_reduce_(0, i.unsqueeze(-1).expand_as(excess), excess, "amax")
    allowed = (worst <= tol) | hold
    return allowed.reshape(*batch, k, p)


class ConnectivityShield(TensorDictModuleBase):
    """Wraps a policy: every action that could break a visibility link is replaced.

    The replacement is the policy's most likely allowed action (its logits masked to the
    allowed ones), or a sample from those masked logits under random exploration (so a
    stochastic policy's allowed actions keep their relative probabilities); a policy
    without logits (a control law) gets the allowed action whose waypoint is nearest its
    own. Reads the global state only to emulate each agent's own sensing of its visible
    neighbours (relative positions and velocities).

    Args:
        policy: the wrapped policy (writes ``("agents", "action")``).
        env: the environment (its ``d_lim``, ``dt``, PD gains, force limit, action centres).
    """

    def __init__(self, policy, env):
        super().__init__()
        self.policy = policy
        self.params = {"d_lim": env.geometry.d_lim, **env.gains.as_dict()}
        self.register_buffer("centres", env.action_centres.clone())
        reach = env.kp * float(safe_norm(self.centres).max())
        if reach > env.u_max:  # speeds stay <= kp max|c| / kd, so "hold" (-kd v) then never saturates
            raise ValueError(
                f"connectivity shield needs kp * (largest waypoint distance) <= u_max for its braking model, "
                f"got {reach:.3g} > {env.u_max:.3g}"
            )
        graph = keys.NEIGHBOURS if getattr(env, "sparse", False) else keys.ADJACENCY  # the env's layout
        self.graph_key = graph
        self.in_keys = list(dict.fromkeys([*policy.in_keys, keys.POSITIONS, keys.VELOCITIES, graph]))
        self.out_keys = list(dict.fromkeys([*policy.out_keys, keys.ACTION, keys.SHIELD_CHANGED]))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict = self.policy(tensordict)
        action = tensordict.get(keys.ACTION)
        allowed = link_keeping_actions(
            tensordict.get(keys.POSITIONS), tensordict.get(keys.VELOCITIES), tensordict.get(self.graph_key),
            self.centres, **self.params,
        )
        ok = allowed.gather(-1, action.unsqueeze(-1)).squeeze(-1)
        tensordict.set(keys.SHIELD_CHANGED, ~ok)  # counted by run_episodes
        if ok.all():
            return tensordict
        logits = tensordict.get(keys.LOGITS, None)
        if logits is None:  # a law: the allowed waypoint nearest the chosen one
            score = -squared_norm(self.centres.unsqueeze(0) - self.centres[action].unsqueeze(-2))
        else:
            score = logits
        score = score.masked_fill(~allowed, -torch.inf)
        if logits is not None and exploration_type() not in (ExplorationType.DETERMINISTIC, ExplorationType.MODE):
            replacement = torch.distributions.Categorical(logits=score).sample()
        else:
            replacement = score.argmax(-1)
        tensordict.set(keys.ACTION, torch.where(ok, action, replacement))
        return tensordict
