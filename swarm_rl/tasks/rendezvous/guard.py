"""Rendezvous's guard law (``guard:NAME``, :mod:`swarm_rl.deploy.guard`): a holding agent
that sees the swarm has not met steps towards its neighbourhood's centre."""

from __future__ import annotations

import torch

from swarm_rl.core.geometry import safe_norm
from swarm_rl.core.sec import smallest_enclosing_circle
from swarm_rl.deploy.guard import holds, step_towards
from swarm_rl.experts.laws import local_view, seen_values


def rendezvous_guard(
    positions: torch.Tensor,
    graph: torch.Tensor,
    centres: torch.Tensor,
    *,
    action: torch.Tensor,
    eps: float,
    relative: torch.Tensor | None = None,
    failed: torch.Tensor | None = None,
) -> torch.Tensor:
    """``action``, except that an agent holding while it sees a working neighbour farther
    than ``eps`` (the swarm's diameter then exceeds ``eps``) steps towards the centre of the
    smallest circle around itself and its working neighbours (the circumcenter law's goal),
    by a moving action even where that centre lies within the hold cell; an agent at that
    centre itself keeps holding.

    positions [*B, K, 2], graph: adjacency [*B, K, K] bool or neighbour lists [*B, K, D],
    centres [P, 2], action [*B, K] the policy's, relative: measured offsets as in
    :func:`~swarm_rl.tasks.rendezvous.circumcenter_law`, failed [*B, K] bool: agents that no
    longer move (left out, as the goal's diameter leaves them) -> [*B, K] int64
    """
    if positions.shape[-2] == 0:  # an empty swarm: nothing to guard
        return action.long()
    offsets, seen = local_view(positions, graph, relative)  # [*B, K, N, 2], [*B, K, N]
    if failed is not None:  # a working agent sees the working ones (itself among them); failed agents do not move
        working = seen & ~seen_values(failed.unsqueeze(-1), graph).squeeze(-1)
        seen = torch.where(failed.unsqueeze(-1), seen, working)
    far = ((safe_norm(offsets) > eps) & seen).any(-1)  # [*B, K]
    centre, _ = smallest_enclosing_circle(offsets, seen)  # [*B, K, 2], agent frame
    stalled = holds(action, centres) & far & (safe_norm(centre) > 0)
    return torch.where(stalled, step_towards(centre, centres), action)
