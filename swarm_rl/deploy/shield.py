"""The connectivity shield around a policy: no visibility link of the start ever breaks.

:class:`ConnectivityShield` wraps a TorchRL policy for a batch of swarms;
:class:`AgentShield` is the same filter for one robot, from what it senses (exported next
to the policy by :mod:`swarm_rl.export`). The maths, and why it works, is in
:mod:`swarm_rl.core.links`.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn
from torchrl.envs.utils import ExplorationType, exploration_type

from swarm_rl import keys
from swarm_rl.core.geometry import safe_norm
from swarm_rl.core.links import agent_link_keeping_actions, link_keeping_actions, nearest_allowed


def check_braking_model(centres: torch.Tensor, *, kp: float, u_max: float) -> None:
    """A ValueError unless ``kp * (largest waypoint distance) <= u_max``: speeds then stay
    <= ``kp max|c| / kd``, so "hold" (``-kd v``) never saturates and the braking points of
    :mod:`swarm_rl.core.links` are exact."""
    reach = kp * float(safe_norm(centres).max())
    if reach > u_max:
        raise ValueError(
            f"connectivity shield needs kp * (largest waypoint distance) <= u_max for its braking model, "
            f"got {reach:.3g} > {u_max:.3g}"
        )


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
        check_braking_model(self.centres, kp=env.kp, u_max=env.u_max)
        graph = env.graph_key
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
        if logits is None:  # a law
            tensordict.set(keys.ACTION, nearest_allowed(action, allowed, self.centres))
            return tensordict
        score = logits.masked_fill(~allowed, -torch.inf)
        if exploration_type() not in (ExplorationType.DETERMINISTIC, ExplorationType.MODE):
            replacement = torch.distributions.Categorical(logits=score).sample()
        else:
            replacement = score.argmax(-1)
        tensordict.set(keys.ACTION, torch.where(ok, action, replacement))
        return tensordict


class AgentShield(nn.Module):
    """One robot's connectivity shield: the action it takes from its policy's scores and what
    it senses. Equal, robot by robot, to :class:`ConnectivityShield` around the policy's
    most likely action.

    scores [P] (the policy's probabilities or logits), velocity [2] its own, offsets [D, 2]
    the visible neighbours' positions relative to it, velocities [D, 2] theirs, seen [D]
    bool (``False`` marks padding rows) -> action [] int64

    Args:
        centres: [P, 2] the waypoint offsets of the actions.
        d_lim, dt, kp, kd, u_max: visibility radius and the waypoint controller.
    """

    def __init__(self, centres: torch.Tensor, *, d_lim: float, dt: float, kp: float, kd: float, u_max: float):
        super().__init__()
        check_braking_model(centres, kp=kp, u_max=u_max)
        self.register_buffer("centres", centres.detach().clone().float())
        self.params = {"d_lim": d_lim, "dt": dt, "kp": kp, "kd": kd, "u_max": u_max}

    def forward(self, scores: torch.Tensor, velocity: torch.Tensor, offsets: torch.Tensor,
                velocities: torch.Tensor, seen: torch.Tensor) -> torch.Tensor:
        allowed = agent_link_keeping_actions(velocity, offsets, velocities, seen, self.centres, **self.params)
        return scores.masked_fill(~allowed, -torch.inf).argmax(-1)
