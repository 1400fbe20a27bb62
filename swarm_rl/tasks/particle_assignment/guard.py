"""Particle assignment's guard law (``guard:NAME``, :mod:`swarm_rl.deploy.guard`): a holding
agent with an uncovered target in sight heads for it, keepers stay, a relay draws free
agents towards targets out of sight. The relay's messages go through the policy's
:class:`~swarm_rl.modules.channel.MessageChannel`, so its dropout and noise reach them."""

from __future__ import annotations

import torch

from swarm_rl.core.geometry import nearest_action, safe_norm
from swarm_rl.core.cells import cover_counts, radius_pairs
from swarm_rl.deploy.guard import holds, step_towards
from swarm_rl.experts.laws import delivered_links, local_view, seen_values


RELAY_ROUNDS = 8  # message rounds per step of the particle-assignment guard's relay (one number each)


def assignment_guard(
    positions: torch.Tensor,
    targets: torch.Tensor,
    graph: torch.Tensor,
    centres: torch.Tensor,
    *,
    action: torch.Tensor,
    eps: float,
    d_lim: float,
    rounds: int = RELAY_ROUNDS,
    channel=None,
) -> torch.Tensor:
    """``action``, except for the agents whose view shows it wrong (module docstring).

    A *keeper* is the nearest agent covering some target (within ``eps``); the other agents
    are *free*: they may leave without uncovering anything.

    - A holding free agent that sees (within ``d_lim``) an uncovered target to which no
      visible free agent is nearer heads for the nearest such target.
    - A holding keeper that sees an uncovered target to which no visible agent is nearer,
      and which no free agent it sees can see, heads for it (its own target is then taken
      by the agent nearest to it: one link of the expert's chain of reassignments).
    - A keeper that sees no uncovered target heads for (stays on) the nearest it keeps.
    - A holding free agent with nothing to head for follows the *relay*: each agent's path
      length to an uncovered target, its own sight's distance refined over ``rounds``
      message rounds (each agent sends one number to those it sees, per round), so that a
      target seen by someone up to ``rounds`` hops away draws it towards the neighbour that
      lies on the shortest path. The numbers travel through ``channel`` (a
      :class:`~swarm_rl.modules.channel.MessageChannel`; ``None``: a perfect one): each
      round's message ``j -> i`` is lost or noisy as the channel's faults say.

    positions [*B, K, 2], targets [*B, M, 2], graph: adjacency [*B, K, K] bool or neighbour
    lists [*B, K, D], centres [P, 2], action [*B, K] the policy's -> [*B, K] int64. Every test
    reads what the agent senses (and, for the relay, hears), which needs ``2 eps <= d_lim``
    (the defaults: 0.7 <= 1): the agents that could cover a target it covers are then within
    its sight. Work grows with the agent-target pairs within ``max(d_lim, eps)`` times the
    agents each sees (all K on the dense layout, its neighbour lists' width on the sparse
    one), and with ``rounds`` times the agents each sees.
    """
    if 2 * eps > d_lim:
        raise ValueError(f"the particle-assignment guard needs 2 eps <= d_lim (an agent must see every agent "
                         f"that could share its target), got eps = {eps:g}, d_lim = {d_lim:g}")
    if not isinstance(rounds, int) or isinstance(rounds, bool) or rounds < 1:
        raise ValueError(f"the particle-assignment guard's relay rounds must be an integer >= 1, got {rounds!r}")
    if positions.shape[-2] == 0:  # an empty swarm: nothing to guard
        return action.long()
    shape, flat = positions.shape[:-1], positions.shape[:-1].numel()
    pairs = radius_pairs(positions, targets, radius=max(d_lim, eps))
    gap = torch.stack([pairs.dx, pairs.dy], dim=-1)  # [E, 2] target - agent
    length = safe_norm(gap)
    num_targets = targets.shape[:-1].numel()
    covers = pairs.sq < eps * eps
    uncovered = (cover_counts(pairs, eps, num_targets)[pairs.col] == 0) & (pairs.sq <= d_lim * d_lim)
    nearest_cover = length.new_full((num_targets,), torch.inf).scatter_reduce_(
        0, pairs.col[covers], length[covers], "amin")
    kept = covers & (length == nearest_cover[pairs.col])  # [E] the agent is its target's nearest coverer
    keeper = torch.zeros(flat, dtype=torch.bool, device=positions.device)
    keeper[pairs.row[kept]] = True
    sees_uncovered = torch.zeros_like(keeper)
    sees_uncovered[pairs.row[uncovered]] = True
    keep, keep_to = _nearest_per_agent(pairs.row[kept], gap[kept], flat)
    keep &= ~sees_uncovered

    offsets, seen = local_view(positions, graph, None)  # [*B, K, N, 2] self + neighbours
    n = offsets.shape[-2]
    offsets, seen = offsets.reshape(flat, n, 2), seen.reshape(flat, n)
    free_seen = seen_values((~keeper).view(*shape, 1), graph).reshape(flat, n) & seen  # [A, N]
    row, to = pairs.row[uncovered], gap[uncovered]
    others = safe_norm(to.unsqueeze(-2) - offsets[row])  # [E', N] each seen agent's distance to the target
    nearer = (others < length[uncovered].unsqueeze(-1)) & seen[row]
    claim = torch.where(keeper[row],
                        ~nearer.any(-1) & ~((others <= d_lim) & free_seen[row]).any(-1),
                        ~(nearer & free_seen[row]).any(-1))
    claims, go_to = _nearest_per_agent(row[claim], to[claim], flat)
    holding = holds(action, centres).reshape(-1)

    reach = length.new_full((flat,), torch.inf).scatter_reduce_(0, row, length[uncovered], "amin")
    link = safe_norm(offsets)
    others_only = seen & (link > 0)
    for _ in range(rounds):
        heard, links = seen_values(reach.view(*shape, 1), graph).reshape(flat, n), others_only
        if channel is not None and not channel.perfect:
            heard = channel.corrupt(heard)
            delivered = delivered_links(channel, graph)  # None: no message lost
            links = links if delivered is None else links & delivered.reshape(flat, n)
        via = torch.where(links, heard + link, torch.inf)
        best, hop = via.min(-1)  # the neighbour on the shortest path heard of this round
        reach = torch.minimum(reach, best)
    relay = ~keeper & holding & ~sees_uncovered & best.isfinite()
    relay_to = offsets.gather(1, hop.view(flat, 1, 1).expand(flat, 1, 2)).squeeze(1)

    go = claims & holding
    heading = torch.where(keep.unsqueeze(-1), keep_to, go_to)
    out = torch.where(keep | go, nearest_action(heading, centres), step_towards(relay_to, centres))
    return torch.where((keep | go | relay).view(action.shape), out.view(action.shape), action)


def _nearest_per_agent(row: torch.Tensor, offset: torch.Tensor, num_agents: int):
    """Of the offsets [E, 2] listed per agent (flat index ``row``), each agent's shortest
    (ties: the first listed): (has one [A] bool, offset [A, 2], zeros where none)."""
    length = safe_norm(offset)
    nearest = torch.full((num_agents,), torch.inf, dtype=offset.dtype, device=offset.device)
    nearest.scatter_reduce_(0, row, length, "amin")
    edges = torch.arange(row.shape[0], device=row.device)
    first = torch.full((num_agents,), row.shape[0], dtype=torch.int64, device=row.device)
    pick = length == nearest[row]
    first.scatter_reduce_(0, row[pick], edges[pick], "amin")  # one edge per agent
    has = first < row.shape[0]
    chosen = torch.cat([offset, offset.new_zeros(1, 2)])[first]  # index E: no edge, zeros
    return has, chosen
