"""The guard: a learned action is replaced where the agent's own view proves it wrong.

A learned policy can stop short: a rendezvous swarm compact but still wider than ``eps``
whose agents all choose "hold" (the 10:1 line starts behind the shield), or a particle
assignment where an uncovered target sits a few hundredths beyond ``eps`` from the agents
that see it, every one of them covering another target and holding (the deadlocks of
docs/guide.md). And it can walk away from work done: an agent that alone covers a target
leaves it after every target is covered. A task's *guard law* reads what one agent senses
and the policy's action, and returns the action the agent takes: the policy's, except
where the agent's view shows that action to be wrong. Everything else the policy does is
kept.

- Rendezvous (:func:`rendezvous_guard`): an agent that holds while it sees a working
  neighbour farther than ``eps`` (the swarm has not met) steps towards the circumcenter
  law's goal (the SEC centre of itself and its neighbours). A met swarm is never touched.
- Particle assignment (:func:`assignment_guard`): an agent that holds while it sees an
  uncovered target, and no agent nearer to it that could go (a free agent: one whose
  leaving uncovers nothing), heads for it. A keeper (the nearest agent on some target)
  goes only where no free agent it sees can see the target; its own target is then taken
  by the agent nearest to it: the chain of reassignments the bottleneck expert makes at
  once, one link at a time. A keeper that sees no uncovered target stays on its target,
  whatever the policy chose: with every target in sight covered it has nothing to gain by
  leaving. And a free agent that holds with nothing in sight follows a relay: the agents
  pass on, over a few message rounds, how far each is from an uncovered target, and it
  steps towards the neighbour on the shortest path to one.

Put the connectivity shield outside the guard (``shield:guard:NAME``): the guard's actions
are then filtered like the policy's.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from swarm_rl import keys
from swarm_rl.core.geometry import nearest_action, safe_norm, squared_norm
from swarm_rl.core.neighbours import cover_counts, radius_pairs
from swarm_rl.core.sec import smallest_enclosing_circle
from swarm_rl.experts.laws import local_view, seen_values
from swarm_rl.experts.policies import present_entries


def hold_action(centres: torch.Tensor) -> int:
    """Index of "hold", the action centre at the origin; a ValueError unless there is one."""
    hold = (safe_norm(centres) == 0).nonzero().flatten()
    if hold.numel() != 1:
        raise ValueError(f"a guard needs exactly one 'hold' action (a zero action centre), found {hold.numel()}")
    return int(hold)


def _holds(action: torch.Tensor, centres: torch.Tensor) -> torch.Tensor:
    """[*B, K] bool: the agents whose action is "hold" (no host sync: a lookup)."""
    return (safe_norm(centres) == 0)[action]


def _step_towards(offset: torch.Tensor, centres: torch.Tensor) -> torch.Tensor:
    """The action nearest ``offset`` [..., 2] among those that move (not "hold"): an agent
    told to move does, even when its goal lies within the hold cell. [...] int64"""
    distance = squared_norm(offset.unsqueeze(-2) - centres.to(offset))  # [..., P]
    return distance.masked_fill(safe_norm(centres) == 0, torch.inf).argmin(-1)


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
    :func:`~swarm_rl.experts.laws.circumcenter_law`, failed [*B, K] bool: agents that no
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
    stalled = _holds(action, centres) & far & (safe_norm(centre) > 0)
    return torch.where(stalled, _step_towards(centre, centres), action)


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
      lies on the shortest path.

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
    holding = _holds(action, centres).reshape(-1)

    reach = length.new_full((flat,), torch.inf).scatter_reduce_(0, row, length[uncovered], "amin")
    link = safe_norm(offsets)
    others_only = seen & (link > 0)
    for _ in range(rounds):
        via = torch.where(others_only, seen_values(reach.view(*shape, 1), graph).reshape(flat, n) + link, torch.inf)
        best, hop = via.min(-1)  # the neighbour on the shortest path heard of this round
        reach = torch.minimum(reach, best)
    relay = ~keeper & holding & ~sees_uncovered & best.isfinite()
    relay_to = offsets.gather(1, hop.view(flat, 1, 1).expand(flat, 1, 2)).squeeze(1)

    go = claims & holding
    heading = torch.where(keep.unsqueeze(-1), keep_to, go_to)
    out = torch.where(keep | go, nearest_action(heading, centres), _step_towards(relay_to, centres))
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


class Guard(TensorDictModuleBase):
    """Wraps a policy: its action goes through the task's guard law (module docstring).
    Reads the global state only to emulate each agent's own sensing, as the laws do.

    Args:
        policy: the wrapped policy (writes ``("agents", "action")``).
        law: the task's guard law, its constants bound (``eps`` and the law's ``params``),
            called as ``law(*[td[key] for key in in_keys], centres, action=..., **optional)``.
        in_keys: what the law reads (the env's graph key in place of the adjacency).
        centres: [P, 2] the env's action centres (the one at the origin is "hold").
        optional_keys: keyword arguments of the law passed when the tensordict holds them.
    """

    def __init__(self, policy, law, in_keys, *, centres: torch.Tensor, optional_keys=None):
        super().__init__()
        self.policy = policy
        self.law = law
        self.law_keys = list(in_keys)
        self.optional_keys = dict(optional_keys or {})
        self.register_buffer("centres", centres.clone())
        hold_action(self.centres)  # the laws need one
        self.in_keys = list(dict.fromkeys([*policy.in_keys, *self.law_keys]))
        self.out_keys = list(dict.fromkeys([*policy.out_keys, keys.ACTION, keys.GUARD_CHANGED]))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict = self.policy(tensordict)
        optional = present_entries(tensordict, self.optional_keys)
        wanted = tensordict.get(keys.ACTION)
        action = self.law(*(tensordict.get(key) for key in self.law_keys), self.centres, action=wanted, **optional)
        tensordict.set(keys.ACTION, action)
        tensordict.set(keys.GUARD_CHANGED, action != wanted)  # counted by run_episodes
        return tensordict
