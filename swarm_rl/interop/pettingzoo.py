"""One swarm of any registered task as a PettingZoo ``ParallelEnv``.

``parallel_env(task="rendezvous", num_agents=10, horizon=300)`` builds the task's
environment with :func:`swarm_rl.envs.make_env` (one swarm, ``batch_size=[1]``; the
keyword arguments are the env's, as in config ``env.*``) and steps it for PettingZoo:

- agents ``agent_0 .. agent_{K-1}``; agent ``agent_j`` is row ``j`` of the env;
- observation of an agent: a ``Dict`` with one entry per per-agent entry the env emits
  (``("agents", name)``), that agent's row: ``observation`` (bin counts ``[P]``; particle
  assignment ``[3P]``), ``adjacency`` ``[K]`` (whom it sees) and ``neighbour_bins`` ``[K]``
  (the bin agent ``j`` lies in, ``P`` where it is not visible): what the exported agent
  program needs to route messages (``examples/pettingzoo_agent.py``);
- action of an agent: ``Discrete(P)``, the waypoint bin;
- reward: the team reward the env gives every agent;
- infos of an agent: the env's root metrics (``step_count``, ``diameter`` or
  ``num_covered``, ``goal_steps``) and, with ``expert_labels=True``, the centralized
  expert's action for that agent (``expert_action``: a label, not an observation);
- ``state()``: the global state the env keeps (positions, velocities and, in particle
  assignment, targets), flattened.

The goal is the swarm's: every agent terminates at the step the goal holds (or is truncated
at ``horizon``) and all leave ``agents`` together. ``reset(seed=s)`` reseeds the env's
generator, so the episode depends only on ``s`` and the actions; reset ``options`` are
accepted (PettingZoo passes them) and unused. Requires ``pip install swarm-rl[pettingzoo]``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from pettingzoo import ParallelEnv
from torchrl.envs.utils import step_mdp

from swarm_rl import keys
from swarm_rl.envs import SwarmEnv
from swarm_rl.tasks import make_env, option_names
from swarm_rl.interop.spaces import agent_space, numpy_dtype, per_agent

LABELS = (keys.EXPERT_ACTION, keys.ALLOWED_ACTIONS)  # per-agent entries that go to infos, not to the observation
NOT_OPTIONS = {"num_agents", "batch_size", "seed"}  # set by parallel_env and reset(seed=...)
RENDER_MODES = (None, "rgb_array")


def parallel_env(*, task: str, num_agents: int, render_mode: str | None = None, **options) -> SwarmParallelEnv:
    """A PettingZoo ``ParallelEnv`` of one swarm of ``num_agents`` in ``task``; ``options``
    are the env's keyword arguments (an unknown one is a ValueError naming it)."""
    allowed = option_names(task) - NOT_OPTIONS
    unknown = sorted(set(options) - allowed)
    if unknown:
        raise ValueError(f"unknown option {unknown[0]!r} for the {task} env; allowed: {', '.join(sorted(allowed))}")
    if render_mode not in RENDER_MODES:
        raise ValueError(f"render_mode must be one of {list(RENDER_MODES)}, got {render_mode!r}")
    options.setdefault("expert_labels", False)  # the centralized expert costs time; ask for its labels
    env = make_env(task, num_agents=num_agents, batch_size=[1], **options)
    return SwarmParallelEnv(env, render_mode=render_mode)


class SwarmParallelEnv(ParallelEnv):
    """PettingZoo's parallel API over a :class:`~swarm_rl.envs.SwarmEnv` of batch ``[1]``
    (build it with :func:`parallel_env`)."""

    metadata = {"render_modes": ["rgb_array"], "is_parallelizable": True}

    def __init__(self, env: SwarmEnv, *, render_mode: str | None = None):
        if tuple(env.batch_size) != (1,):
            raise ValueError(f"the env must hold one swarm (batch_size [1]), got {list(env.batch_size)}")
        self.env, self.render_mode = env, render_mode
        self.metadata = {**self.metadata, "name": f"swarm_rl_{env.task}_v0"}
        self.possible_agents = [f"agent_{j}" for j in range(env.num_agents)]
        self.agents: list[str] = []
        spec = env.full_observation_spec_unbatched
        entries = {name: s for name, s in spec[keys.AGENTS].items() if (keys.AGENTS, name) not in LABELS}
        self.observation_spaces = {  # one object per agent, each seeded on its own
            a: spaces.Dict({name: agent_space(s, name) for name, s in entries.items()}) for a in self.possible_agents
        }
        self._obs_spaces = dict(self.observation_spaces[self.possible_agents[0]].spaces)  # dtypes of the entries
        self.action_spaces = {a: agent_space(env.full_action_spec_unbatched[keys.ACTION], "action")
                              for a in self.possible_agents}
        self._labels = {key[1]: agent_space(spec[key], key[1]) for key in LABELS if key in spec.keys(True)}
        self._metrics = [name for name in spec.keys() if name not in (keys.AGENTS, keys.STATE)]
        self._state_keys = [(keys.STATE, name) for name in spec[keys.STATE].keys()]
        size = sum(spec[key].shape.numel() for key in self._state_keys)
        dtype = numpy_dtype(spec[self._state_keys[0]].dtype)
        self.state_space = spaces.Box(-np.inf, np.inf, shape=(size,), dtype=dtype)
        self._td = None  # the env's last output

    # ----- spaces ------------------------------------------------------------------
    def observation_space(self, agent: str) -> spaces.Dict:
        """The same object at every call (PettingZoo seeds and compares it)."""
        return self.observation_spaces[self._known(agent)]

    def action_space(self, agent: str) -> spaces.Discrete:
        return self.action_spaces[self._known(agent)]

    def _known(self, agent: str) -> str:
        if agent not in self.action_spaces:
            raise ValueError(f"unknown agent {agent!r}; agents are agent_0 .. agent_{self.env.num_agents - 1}")
        return agent

    # ----- episode -----------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            self.env.set_seed(int(seed))
        self._td = self.env.reset()
        self.agents = list(self.possible_agents)
        return self._observations(), self._infos()

    def step(self, actions: dict[str, Any]):
        if not self.agents:
            raise ValueError("step() needs a running episode: call reset() first (every agent has left)")
        self._td.set(keys.ACTION, self._action_tensor(actions))
        out = self.env.step(self._td)
        self._td = step_mdp(out, keep_other=True)
        nxt = out["next"]
        rewards = nxt.get(keys.REWARD)[0, :, 0].tolist()  # [K] the team reward, every agent's
        terminated, truncated = bool(nxt.get(keys.TERMINATED).item()), bool(nxt.get(keys.TRUNCATED).item())
        observations, infos = self._observations(), self._infos()
        agents, self.agents = self.agents, ([] if terminated or truncated else self.agents)
        return (observations, dict(zip(agents, rewards)), dict.fromkeys(agents, terminated),
                dict.fromkeys(agents, truncated), infos)

    def _action_tensor(self, actions: dict[str, Any]) -> torch.Tensor:
        """{agent: action} of every live agent -> [1, K] int64, each checked against its space."""
        stray = sorted(set(actions) - set(self.agents))
        if stray:
            raise ValueError(f"actions for an agent that is not live: {stray[0]!r}")
        chosen = []
        for agent in self.possible_agents:
            if agent not in actions:
                raise ValueError(f"actions has no action for the live agent {agent!r}")
            if not self.action_spaces[agent].contains(actions[agent]):
                raise ValueError(f"actions[{agent!r}] must be an integer in [0, {self.env.num_bins}), "
                                 f"got {actions[agent]!r}")
            chosen.append(int(actions[agent]))
        return torch.tensor([chosen], dtype=torch.int64, device=self.env.device)

    def _rows(self, entries: dict[str, spaces.Space]) -> list[dict[str, Any]]:
        """Per-agent entries of the last output -> K dicts {name: that agent's value}."""
        rows = {name: per_agent(self._td.get((keys.AGENTS, name))[0], space) for name, space in entries.items()}
        return [{name: rows[name][j] for name in rows} for j in range(self.env.num_agents)]

    def _observations(self) -> dict[str, dict[str, np.ndarray]]:
        return dict(zip(self.possible_agents, self._rows(self._obs_spaces)))

    def _infos(self) -> dict[str, dict[str, Any]]:
        metrics = {name: self._td.get(name).item() for name in self._metrics}
        return {a: {**metrics, **labels} for a, labels in zip(self.possible_agents, self._rows(self._labels))}

    # ----- state and rendering -----------------------------------------------------
    def state(self) -> np.ndarray:
        """The env's global state (its ``"state"`` entries, flattened in spec order; bool
        entries as 0/1)."""
        if self._td is None:
            raise ValueError("state() needs reset() first")
        parts = [self._td.get(key)[0].reshape(-1).cpu().to(torch.float64) for key in self._state_keys]  # flags: 0/1
        return torch.cat(parts).numpy().astype(self.state_space.dtype)

    def render(self) -> np.ndarray | None:
        """``render_mode="rgb_array"``: the swarm as an RGB image ``[H, W, 3]`` uint8 (the
        frames of ``swarm-rl render``); ``None`` without a render mode."""
        if self.render_mode is None:
            return None
        if self._td is None:
            raise ValueError("render() needs reset() first")
        from swarm_rl.evaluation.render import frame_image

        return frame_image(self._td, env=self.env, step=int(self._td.get(keys.STEP_COUNT).item()))

    def close(self) -> None:
        self.agents = []
