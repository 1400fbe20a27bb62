"""PettingZoo interop: one swarm of each task as a ParallelEnv, checked by PettingZoo's own tests."""

import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

from swarm_rl import keys
from swarm_rl.tasks import make_env, task_names

pytest.importorskip("pettingzoo")
from pettingzoo.test import parallel_api_test, parallel_seed_test  # noqa: E402

from swarm_rl.evaluation.policies import load_learned_policy  # noqa: E402
from swarm_rl.io.checkpoint import load, observed_blocks  # noqa: E402
from swarm_rl.export import export_agent  # noqa: E402
from gymnasium import spaces  # noqa: E402
from torchrl.data import Binary, Bounded, Categorical, OneHot, Unbounded  # noqa: E402

from swarm_rl.interop.pettingzoo import parallel_env  # noqa: E402
from swarm_rl.interop.spaces import agent_space, per_agent  # noqa: E402
from examples_loader import load_example  # tests/examples_loader.py

ROOT = Path(__file__).resolve().parents[1]
TASKS = task_names()  # every registered task
K = 5


def _example():
    return load_example("pettingzoo_agent")


@pytest.mark.parametrize("spec, expected", [
    (Binary(n=4, shape=(3, 4), dtype=torch.bool), spaces.MultiBinary(4)),
    (Categorical(10, shape=(3, 4)), spaces.MultiDiscrete(np.full(4, 10))),
    (Categorical(9, shape=(3,)), spaces.Discrete(9)),
    (Bounded(0, 5, shape=(3, 9), dtype=torch.float32), spaces.Box(0, 5, (9,), np.float32)),
    (Unbounded(shape=(3, 2), dtype=torch.float32), spaces.Box(-np.inf, np.inf, (2,), np.float32)),
    (Unbounded(shape=(3, 1), dtype=torch.int64),
     spaces.Box(np.iinfo(np.int64).min, np.iinfo(np.int64).max, (1,), np.int64)),
])
def test_agent_space_is_one_agents_share_of_the_spec(spec, expected):
    space = agent_space(spec, "entry")
    assert space == expected
    values = per_agent(spec.rand(), space)  # [3, ...] -> 3 values of one agent each
    assert len(values) == 3 and all(space.contains(v) for v in values)


@pytest.mark.parametrize("spec, message", [
    (Bounded(torch.zeros(3, 2), torch.arange(1.0, 7.0).view(3, 2), shape=(3, 2)), "'entry': the agents' bounds differ"),
    (OneHot(4, shape=(3, 4)), "'entry': no gymnasium space for a OneHot spec"),
])
def test_agent_space_names_a_spec_it_cannot_convert(spec, message):
    with pytest.raises(TypeError, match=message):
        agent_space(spec, "entry")


def _random_actions(env, generator: np.random.Generator) -> dict:
    return {agent: np.int64(generator.integers(env.action_space(agent).n)) for agent in env.agents}


@pytest.mark.parametrize("task", TASKS)
def test_pettingzoo_parallel_api_test_passes_without_warnings(task):
    env = parallel_env(task=task, num_agents=K)  # random actions: truncated at the horizon, 500 steps
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the API test reports its softer findings as warnings
        parallel_api_test(env)


@pytest.mark.parametrize("task", TASKS)
def test_pettingzoo_parallel_seed_test_passes(task):
    parallel_seed_test(lambda: parallel_env(task=task, num_agents=K))


@pytest.mark.parametrize("task", TASKS)
def test_the_aec_conversion_passes_pettingzoo_api_and_seed_tests(task):
    from pettingzoo.test import api_test, seed_test
    from pettingzoo.utils.conversions import parallel_to_aec

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # an agent that sees nobody observes zero counts: a real observation, not a bug
        warnings.filterwarnings("ignore", message="Observation numpy array is all zeros")
        api_test(parallel_to_aec(parallel_env(task=task, num_agents=K, horizon=50)), num_cycles=200)
    seed_test(lambda: parallel_to_aec(parallel_env(task=task, num_agents=K, horizon=50)), num_cycles=50)


def test_seed_test_fails_for_an_env_whose_reset_ignores_the_seed():
    def unseeded():
        env = parallel_env(task="rendezvous", num_agents=K, horizon=30)
        env.env.set_seed = lambda seed: None  # each env keeps its random construction seed
        return env

    with pytest.raises(AssertionError, match="after reset"):
        parallel_seed_test(unseeded)


@pytest.mark.parametrize("task", TASKS)
def test_observations_are_the_env_rows_and_lie_in_their_spaces(task):
    env = parallel_env(task=task, num_agents=K, horizon=30)
    reference = make_env(task, num_agents=K, batch_size=[1], seed=3, expert_labels=False, horizon=30)
    observations, infos = env.reset(seed=3)
    td = reference.reset()
    generator = np.random.default_rng(0)
    for _ in range(12):
        for j, agent in enumerate(env.possible_agents):
            obs = observations[agent]
            assert env.observation_space(agent).contains(obs)
            assert set(obs) == {"observation", "adjacency", "neighbour_bins"}
            for name in obs:
                np.testing.assert_array_equal(obs[name], td.get((keys.AGENTS, name))[0, j].numpy())
            assert infos[agent]["step_count"] == td.get(keys.STEP_COUNT).item()
        actions = _random_actions(env, generator)
        observations, rewards, _, _, infos = env.step(actions)
        td.set(keys.ACTION, torch.tensor([[int(actions[a]) for a in env.possible_agents]]))
        td = reference.step(td)
        assert list(rewards.values()) == td.get(("next", *keys.REWARD))[0, :, 0].tolist()
        td = step_mdp(td)
    assert env.observation_space("agent_0")["observation"].shape == (reference.observation_dim,)
    assert env.observation_space("agent_0")["observation"] is not env.observation_space("agent_1")["observation"]
    assert env.action_space("agent_4").n == reference.num_bins


@pytest.mark.parametrize("task", TASKS)
def test_state_is_the_flattened_global_state(task):
    env = parallel_env(task=task, num_agents=K)
    env.reset(seed=1)
    td = make_env(task, num_agents=K, batch_size=[1], seed=1, expert_labels=False).reset()
    parts = [(keys.STATE, name) for name in td[keys.STATE].keys()]  # positions, velocities, then the task's
    assert parts[:2] == [keys.POSITIONS, keys.VELOCITIES]
    expected = torch.cat([td.get(key)[0].reshape(-1).float() for key in parts]).numpy()
    state = env.state()
    assert env.state_space.contains(state)
    np.testing.assert_array_equal(state, expected)
    assert np.abs(state[: 2 * K]).max() > 0  # positions, then velocities (zero at a start)


def test_every_agent_terminates_at_the_goal_and_leaves_together():
    env = parallel_env(task="rendezvous", num_agents=7, expert_labels=True)
    observations, infos = env.reset(seed=5)
    steps = 0
    while env.agents:
        actions = {agent: infos[agent]["expert_action"] for agent in env.agents}  # the expert's labels
        assert all(env.action_space(agent).contains(a) for agent, a in actions.items())
        observations, rewards, terminations, truncations, infos = env.step(actions)
        steps += 1
    assert steps < env.env.horizon
    assert all(terminations.values()) and not any(truncations.values())
    assert set(terminations) == set(env.possible_agents) and env.agents == []
    assert infos["agent_0"]["diameter"] <= env.env.eps
    with pytest.raises(ValueError, match="call reset"):
        env.step(actions)


def test_render_rgb_array_draws_the_swarm():
    env = parallel_env(task="particle_assignment", num_agents=K, render_mode="rgb_array")
    env.reset(seed=0)
    image = env.render()
    assert image.dtype == np.uint8 and image.ndim == 3 and image.shape[-1] == 3
    assert len(np.unique(image.reshape(-1, 3), axis=0)) > 3  # agents and targets, not a blank canvas
    assert parallel_env(task="rendezvous", num_agents=K).render() is None


@pytest.mark.parametrize("kwargs, message", [
    ({"task": "rendezvous", "num_agents": K, "horizont": 300}, "unknown option 'horizont' for the rendezvous env"),
    ({"task": "rendezvous", "num_agents": K, "batch_size": [4]}, "unknown option 'batch_size'"),
    ({"task": "rendezvous", "num_agents": K, "target_offset": 1.0}, "unknown option 'target_offset'"),
    ({"task": "flocking", "num_agents": K}, "task must be one of"),
    ({"task": "rendezvous", "num_agents": 1}, "num_agents must be an integer >= 2"),
    ({"task": "particle_assignment", "num_agents": K, "eps": -1.0}, "eps must be a positive"),
    ({"task": "rendezvous", "num_agents": K, "render_mode": "human"}, "render_mode must be one of"),
])
def test_bad_arguments_are_one_line_errors(kwargs, message):
    with pytest.raises(ValueError, match=message) as error:
        parallel_env(**kwargs)
    assert "\n" not in str(error.value)


@pytest.mark.parametrize("change, message", [
    (lambda a: {**a, "agent_2": 9}, r"actions\['agent_2'\] must be an integer in \[0, 9\)"),
    (lambda a: {**a, "agent_2": 1.5}, r"actions\['agent_2'\] must be an integer"),
    (lambda a: {n: v for n, v in a.items() if n != "agent_3"}, "no action for the live agent 'agent_3'"),
    (lambda a: {**a, "agent_7": 0}, "not live: 'agent_7'"),
])
def test_bad_actions_are_one_line_errors(change, message):
    env = parallel_env(task="rendezvous", num_agents=K)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        env.step(change(dict.fromkeys(env.agents, 0)))
    with pytest.raises(ValueError, match="unknown agent 'agent_7'"):
        env.observation_space("agent_7")


@pytest.mark.parametrize("name, agents, seed, max_steps", [
    ("rendezvous_n25", 8, 1, None), ("particle_assignment_n25", 4, 0, None), ("rendezvous_n25", 8, 1, 3),
])
def test_example_drives_every_agent_like_the_torchrl_actor(tmp_path, capsys, name, agents, seed, max_steps):
    program, _ = export_agent(ROOT / "checkpoints" / f"{name}.pt", tmp_path / "agent.pt2")
    example = _example()
    args = [str(program), "--agents", str(agents), "--seed", str(seed)]
    result = example.main(args + ([] if max_steps is None else ["--max-steps", str(max_steps)]))
    task = name.rsplit("_n", 1)[0]
    checkpoint = ROOT / "checkpoints" / f"{name}.pt"
    env = make_env(task, num_agents=agents, batch_size=[1], seed=seed, expert_labels=False,
                   observe=observed_blocks(load(checkpoint)))
    actor = load_learned_policy(checkpoint, env)
    td, actions = env.reset(), []
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        for _ in range(result["steps"]):
            td = actor(td)
            actions.append(td.get(keys.ACTION)[0])
            td = step_mdp(env.step(td), keep_other=True)
    assert torch.equal(result["actions"], torch.stack(actions))  # [T, K]: the messages were routed right
    out = capsys.readouterr().out
    if max_steps is None:
        assert result["goal_step"] == result["steps"] > 3 and td.get(keys.TERMINATED).item()
        assert f"{agents} agents: goal reached in {result['steps']} steps" in out
    else:
        assert result["steps"] == max_steps and result["goal_step"] is None
        assert f"{agents} agents: goal not reached in {max_steps} steps" in out
