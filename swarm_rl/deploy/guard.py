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

Each task's guard law lives in its home (its record's ``guard``):

- Rendezvous (:func:`swarm_rl.tasks.rendezvous.rendezvous_guard`): an agent that holds while it sees a working
  neighbour farther than ``eps`` (the swarm has not met) steps towards the circumcenter
  law's goal (the SEC centre of itself and its neighbours). A met swarm is never touched.
- Particle assignment (:func:`swarm_rl.tasks.particle_assignment.assignment_guard`): an agent that holds while it sees an
  uncovered target, and no agent nearer to it that could go (a free agent: one whose
  leaving uncovers nothing), heads for it. A keeper (the nearest agent on some target)
  goes only where no free agent it sees can see the target; its own target is then taken
  by the agent nearest to it: the chain of reassignments the bottleneck expert makes at
  once, one link at a time. A keeper that sees no uncovered target stays on its target,
  whatever the policy chose: with every target in sight covered it has nothing to gain by
  leaving. And a free agent that holds with nothing in sight follows a relay: the agents
  pass on, over a few message rounds, how far each is from an uncovered target, and it
  steps towards the neighbour on the shortest path to one.

Here is the wrapper that runs a law around a policy (:class:`Guard`, which counts every
action it changes) and the helpers the laws share. The guard is an opt-in fallback, never
part of the learned policy. Put the connectivity shield outside the guard
(``shield:guard:NAME``): the guard's actions are then filtered like the policy's.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from swarm_rl import keys
from swarm_rl.core.geometry import safe_norm, squared_norm
from swarm_rl.experts.policies import hold_action, present_entries


def holds(action: torch.Tensor, centres: torch.Tensor) -> torch.Tensor:
    """[*B, K] bool: the agents whose action is "hold" (no host sync: a lookup)."""
    return (safe_norm(centres) == 0)[action]


def step_towards(offset: torch.Tensor, centres: torch.Tensor) -> torch.Tensor:
    """The action nearest ``offset`` [..., 2] among those that move (not "hold"): an agent
    told to move does, even when its goal lies within the hold cell. [...] int64"""
    distance = squared_norm(offset.unsqueeze(-2) - centres.to(offset))  # [..., P]
    return distance.masked_fill(safe_norm(centres) == 0, torch.inf).argmin(-1)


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
