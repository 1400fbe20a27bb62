"""What a :class:`~swarm_rl.envs.SwarmEnv` emits about a batch of states: the agents'
observations (the task's features and the further blocks of ``observe``) and graph, the
reward, the goal's bookkeeping (``goal_hold``), the physics state, and the expert's labels
(filtered by the connectivity shield with ``shield_labels``, which also emits the actions
the shield allows: ``("agents", "allowed_actions")``)."""

from __future__ import annotations

import torch
from tensordict import TensorDict

from swarm_rl import keys
from swarm_rl.core import blocks
from swarm_rl.core.links import link_keeping_actions, nearest_allowed


class Emission:
    """The output methods of :class:`~swarm_rl.envs.SwarmEnv`."""

    def _output(self, state: TensorDict, failed: torch.Tensor | None = None, previous: TensorDict | None = None) -> TensorDict:
        """Everything the env emits about a batch of states (any batch size ``[n]``);
        ``failed`` [n, K] marks failed agents, ``previous`` is the output of the states they
        were stepped from (for rewards that count changes)."""
        obs = self._observe(state, failed)
        goal = obs.pop("goal").unsqueeze(-1)  # [n, 1]
        terminated = goal
        if self.goal_hold:  # terminate once the goal has held goal_hold more steps
            run = goal.long() if previous is None else torch.where(goal, previous[keys.GOAL_STEPS] + 1, 0)
            obs[keys.GOAL_STEPS] = run
            terminated = run > self.goal_hold
        truncated = state["step_count"] >= self.horizon
        k = self.num_agents
        graph = ("neighbours", "neighbour_bins") if self.sparse else ("adjacency", "neighbour_bins")
        agents = {name: obs.pop(name) for name in ("observation", *graph)}
        if self.observe:
            agents["observation"] = torch.cat([agents["observation"], *self._blocks(state, agents[graph[0]],
                                                                                   agents["neighbour_bins"])], dim=-1)
        agents["reward"] = self._reward(state, obs, terminated, previous).unsqueeze(-2).expand(-1, k, 1)
        out = TensorDict(
            {
                keys.AGENTS: TensorDict(agents, batch_size=[*state.batch_size, k], device=self.device),
                keys.STATE: state.select(*self._state_keys()),
                keys.STEP_COUNT: state["step_count"],
                "done": terminated | truncated,
                "terminated": terminated,
                "truncated": truncated,
                **obs,
            },
            batch_size=state.batch_size,
            device=self.device,
        )
        if self.expert_labels:
            graph = agents[graph[0]]
            for key, value in self._expert_entries(state, failed, previous, graph).items():
                out.set(key, value)
            if self.shield_labels:
                allowed = link_keeping_actions(state["positions"], state["velocities"], graph, self.action_centres,
                                               d_lim=self.d_lim, **self.gains.as_dict())
                out.set(keys.ALLOWED_ACTIONS, allowed)
                out.set(keys.EXPERT_ACTION, nearest_allowed(out.get(keys.EXPERT_ACTION), allowed, self.action_centres))
        return out

    def _blocks(self, state: TensorDict, graph: torch.Tensor, bins: torch.Tensor) -> list[torch.Tensor]:
        """The further observation blocks (:attr:`observe`), each [n, K, P]: the generic ones
        of :mod:`swarm_rl.core.blocks`, then the task's own (:meth:`_task_blocks`)."""
        generic = tuple(name for name in self.observe if name in blocks.BLOCKS)
        made = dict(zip(generic, blocks.make_blocks(generic, positions=state["positions"], graph=graph, bins=bins,
                                                    previous=state.get("previous_action", None), d_lim=self.d_lim,
                                                    num_bins=self.num_bins)))
        made.update(self._task_blocks(state, tuple(name for name in self.observe if name not in made)))
        return [made[name] for name in self.observe]
