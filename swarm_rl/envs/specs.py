"""The TorchRL specs of a :class:`~swarm_rl.envs.SwarmEnv`, from its options and hooks."""

from __future__ import annotations

import torch
from torchrl.data import Binary, Bounded, Categorical, Composite, Unbounded

from swarm_rl import keys
from swarm_rl.core import blocks


def make_specs(env) -> None:
    """Set ``env``'s observation, action, reward and done specs (unbatched) and its state names."""
    k, p = env.num_agents, env.num_bins
    ranged = set(env.observe) - {"previous_action"}  # the blocks that count in range steps (<= RANGE_STEPS)
    high = max(k, blocks.RANGE_STEPS) if ranged else k
    agents = {"observation": Bounded(0, high, shape=(k, env.observation_dim), dtype=torch.float32)}
    if env.sparse:  # neighbour lists of a width D that changes with the swarm's degree
        agents["neighbours"] = Categorical(k + 1, shape=(k, -1), dtype=torch.int64)
        agents["neighbour_bins"] = Categorical(p + 1, shape=(k, -1), dtype=torch.int64)
    else:
        agents["adjacency"] = Binary(n=k, shape=(k, k), dtype=torch.bool)
        agents["neighbour_bins"] = Categorical(p + 1, shape=(k, k), dtype=torch.int64)
    if env.expert_labels:
        agents["expert_action"] = Categorical(p, shape=(k,), dtype=torch.int64)
        if env.shield_labels:
            agents["allowed_actions"] = Binary(n=p, shape=(k, p), dtype=torch.bool)
    state = env._state_specs()
    if "previous_action" in env.observe:
        state["previous_action"] = Categorical(p, shape=(k,), dtype=torch.int64)
    env._state_names = tuple(state)
    observation = Composite(
        agents=Composite(agents, shape=(k,)),
        state=Composite(state),
        step_count=Unbounded(shape=(1,), dtype=torch.int64),
        **({keys.GOAL_STEPS: Unbounded(shape=(1,), dtype=torch.int64)} if env.goal_hold else {}),
        **env._extra_specs(),
    )
    for key, spec in (env._expert_plan_specs() if env.expert_labels else {}).items():
        observation[key] = spec
    env.full_observation_spec_unbatched = observation
    env.full_action_spec_unbatched = Composite(
        agents=Composite(action=Categorical(p, shape=(k,), dtype=torch.int64), shape=(k,))
    )
    env.full_reward_spec_unbatched = Composite(
        agents=Composite(reward=Unbounded(shape=(k, 1), dtype=torch.float32), shape=(k,))
    )
    env.full_done_spec_unbatched = Composite(
        {name: Categorical(2, shape=(1,), dtype=torch.bool) for name in ("done", "terminated", "truncated")}
    )
