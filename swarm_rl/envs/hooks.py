"""The hooks a task writes (or inherits) in its :class:`~swarm_rl.envs.SwarmEnv` subclass.

A task samples states (``_sample_states``), says which may start an episode
(``_acceptable``), what its agents see and when its goal holds (``_features``), what its
expert does (``_expert`` or ``_expert_entries``), and optionally its reward, control law,
extra state and root metrics. Each hook receives batches of states in one form: the base
class handles the graph layout, resets, failures and the output (docs/tasks.md).
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDict
from torchrl.data import Unbounded

from swarm_rl import keys
from swarm_rl.core import blocks
from swarm_rl.core.dynamics import pd_control
from swarm_rl.envs import rewards
from swarm_rl.envs.layout import AgentsView


class TaskHooks:
    """The task hooks of :class:`~swarm_rl.envs.SwarmEnv`, with their defaults."""

    #: the task's own optional observation blocks (``observe``), each ``P`` wide: name -> the
    #: factor a network multiplies it by; :meth:`_task_blocks` builds them
    task_blocks: dict[str, float] = {}

    @property
    def swarm_radius(self) -> float:
        """Radius of the disc the initial swarm is drawn from."""
        return self.disc_radius_for(self.num_agents)

    def disc_radius_for(self, num_agents: int) -> float:
        """Radius of the disc that holds ``num_agents`` at the starts' density."""
        return self.disc_radius * math.sqrt(num_agents / 10)

    def _state_keys(self) -> tuple[str, ...]:
        return self._state_names  # the names of _state_specs, fixed in _make_specs

    def _state_specs(self) -> dict:
        """Unbatched specs, by name, of the physics state emitted under ``"state"``: by default
        ``[K, 2]`` floats for each of ``positions``, ``velocities`` (a task adds its own)."""
        k = self.num_agents
        return {name: Unbounded(shape=(k, 2), dtype=torch.float32) for name in ("positions", "velocities")}

    def _sample_states(self, n: int) -> TensorDict:
        raise NotImplementedError

    def _acceptable(self, state: TensorDict, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        """[n] bool: may this sampled state start an episode?"""
        raise NotImplementedError

    def _joined(self, state: TensorDict) -> TensorDict:
        """Sampled states after :data:`~swarm_rl.envs.starts.JOIN_AFTER` rejected rounds,
        changed so that more of them are acceptable (a task that needs connected starts
        joins the few agents a large swarm leaves out); by default unchanged."""
        return state

    def _features(self, state: TensorDict, agents: AgentsView, failed: torch.Tensor | None = None) -> dict:
        """What the task sees of a batch of states: the per-agent ``observation`` [n, K, obs]
        (its blocks, e.g. ``agents.counts`` first), ``goal`` ([n] bool) and the task's root
        metrics (each [n, 1]). ``agents`` is the agents' graph in the env's layout, already
        binned (:class:`AgentsView`); ``failed`` [n, K] marks failed agents (tasks with
        ``supports_failures`` only). Nothing here depends on the layout."""
        raise NotImplementedError

    def _observe(self, state: TensorDict, failed: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """:meth:`_features` and the graph in the env's layout: ``adjacency`` and
        ``neighbour_bins`` [n, K, K] (dense), or ``neighbours`` and ``neighbour_bins``
        [n, K, D] (sparse, :attr:`sparse`)."""
        agents = self._agents_view(state["positions"])
        features = self._features(state, agents, failed)
        return {**features, self.graph_key[-1]: agents.graph, keys.NEIGHBOUR_BINS[-1]: agents.bins}

    def _expert(self, state: TensorDict, failed: torch.Tensor | None = None) -> torch.Tensor:
        raise NotImplementedError

    def _expert_entries(self, state: TensorDict, failed: torch.Tensor | None, previous: TensorDict | None,
                        graph: torch.Tensor) -> dict:
        """The expert's entries of the output by key: its label [n, K] and, for an expert
        that warm-starts from its last plan, that plan (read back from ``previous``, the
        output the states were stepped from; ``None`` at a reset). ``graph``: the states'
        adjacency [n, K, K] (sparse layout: neighbour lists [n, K, D])."""
        return {keys.EXPERT_ACTION: self._expert(state, failed)}

    def _expert_plan_specs(self) -> dict:
        """Unbatched specs, by key, of the plan entries of :meth:`_expert_entries`."""
        return {}

    def _reward(self, state: TensorDict, obs: dict, terminated: torch.Tensor, previous: TensorDict | None) -> torch.Tensor:
        """[n, 1] team reward of arriving in ``state`` (metrics ``obs``) from the output
        ``previous`` (``None`` at a reset, where the reward is never emitted)."""
        return rewards.step_penalty(terminated, self.step_penalty)

    def _control(self, state: TensorDict, offsets: torch.Tensor) -> torch.Tensor:
        return pd_control(offsets, state["velocities"], kp=self.kp, kd=self.kd)

    def _observation_dim(self) -> int:
        """Length of the task's own part of an agent's observation."""
        return self.num_bins

    @property
    def observation_dim(self) -> int:
        """Length of one agent's observation (the task's blocks and :attr:`observe`)."""
        return self._observation_dim() + self.num_bins * len(self.observe)

    @property
    def observation_scales(self) -> tuple[float | None, ...] | None:
        """Per ``P``-wide block of the observation: ``None`` for the task's blocks (counts), the
        factor a network multiplies a further block by (:data:`swarm_rl.core.blocks.SCALES`);
        ``None`` when there are no further blocks."""
        if not self.observe:
            return None
        scales = {**blocks.SCALES, **self.task_blocks}
        return (None,) * (self._observation_dim() // self.num_bins) + tuple(scales[b] for b in self.observe)

    def _task_blocks(self, state: TensorDict, names: tuple[str, ...]) -> dict[str, torch.Tensor]:
        """The task's own blocks ``names`` (of :attr:`task_blocks`) of a batch of states, each
        [n, K, P] float32 of small integers."""
        if names:
            raise NotImplementedError(f"{type(self).__name__} declares the blocks {list(names)} but builds none")
        return {}

    def _extra_specs(self) -> dict:
        """Task-specific root observation specs (unbatched)."""
        return {}
