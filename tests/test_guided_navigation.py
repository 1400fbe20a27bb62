"""Guided navigation: the env's goal, informed agents and observation, its expert and baseline."""

from __future__ import annotations

import math

import pytest
import torch
from torchrl.envs.utils import check_env_specs

from swarm_rl import keys
from swarm_rl.core.geometry import is_connected, radial_bins
from swarm_rl.evaluation import evaluate, run_episodes
from swarm_rl.tasks import GuidedNavigationEnv, get_task, make_env, make_policy
from swarm_rl.tasks.guided_navigation import flocking_law, guided_expert, local_law
from swarm_rl.transforms import ExpertLabels

B, K, L = 3, 7, 2


def _env(**kwargs) -> GuidedNavigationEnv:
    return make_env("guided_navigation", **{"num_agents": K, "batch_size": [B], "seed": 0, **kwargs})


@pytest.mark.parametrize("layout", ["dense", "sparse"])
def test_specs_check_in_both_layouts(layout):
    check_env_specs(_env(neighbours=layout))


def test_exactly_l_agents_are_informed_and_only_they_see_the_goal_bin():
    env = _env(informed=3)
    td = env.reset()
    informed = td[keys.INFORMED]  # [B, K]
    assert (informed.sum(-1) == 3).all()
    p = env.num_bins
    obs = td[keys.OBSERVATION]
    assert obs.shape == (B, K, 2 * p)
    goal_block = obs[..., p:]
    offset = td[keys.GOAL].unsqueeze(-2) - td[keys.POSITIONS]
    expected = torch.nn.functional.one_hot(radial_bins(offset, r_in=env.r_in, num_sectors=env.num_sectors), p)
    assert torch.equal(goal_block[informed], expected[informed].float())
    assert (goal_block[~informed] == 0).all()
    assert torch.equal(obs[..., :p].sum(-1), td[keys.ADJACENCY].sum(-1).float())  # the first block counts neighbours


def test_the_goal_lies_goal_distance_start_radii_from_the_centroid_and_starts_are_connected():
    env = _env(batch_size=[40], goal_distance=1.5)
    td = env.reset()
    gap = (td[keys.GOAL] - td[keys.POSITIONS].mean(-2)).norm(dim=-1)
    torch.testing.assert_close(gap, torch.full((40,), 1.5 * env.swarm_radius))
    assert is_connected(td[keys.ADJACENCY]).all()
    angles = torch.atan2(*(td[keys.GOAL] - td[keys.POSITIONS].mean(-2)).unbind(-1)[::-1])
    assert angles.std() > 1.0  # random directions, not one


def test_the_goal_holds_exactly_when_every_agent_is_within_eps():
    env = _env(batch_size=[2], eps=0.5)
    td = env.reset()
    goal = torch.tensor([[3.0, -1.0], [0.0, 0.0]])
    positions = goal.unsqueeze(-2) + torch.tensor([0.45, 0.0]) * torch.linspace(0, 1, K).view(1, K, 1)
    positions[1, -1] = torch.tensor([0.0, 0.55])  # one agent of swarm 1 just outside
    td.set(keys.POSITIONS, positions)
    td.set(keys.GOAL, goal)
    out = env.reset(td, set_state=True)
    assert out[keys.NUM_ARRIVED].squeeze(-1).tolist() == [K, K - 1]
    step = env.step(out.set(keys.ACTION, torch.zeros(2, K, dtype=torch.int64)))["next"]
    assert step["terminated"].squeeze(-1).tolist() == [True, False]


@pytest.mark.parametrize("name, value", [("informed", 0), ("informed", K + 1), ("eps", 0.0), ("goal_distance", -1.0),
                                         ("start", "moon"), ("patch_of", K)])
def test_bad_options_are_rejected_naming_the_option(name, value):
    with pytest.raises(ValueError, match=name):
        _env(**{name: value})


def test_set_state_rejects_a_non_bool_informed_mask():
    env = _env()
    td = env.reset()
    td.set(keys.INFORMED, td[keys.INFORMED].float())
    with pytest.raises(ValueError, match="informed"):
        env.reset(td, set_state=True)


@pytest.mark.parametrize("k", [10, 23])
def test_the_expert_reaches_the_goal_without_losing_a_link(k):
    env = make_env("guided_navigation", num_agents=k, batch_size=[4], seed=2, expert_labels=False)
    policy = make_policy("centralized", env)
    td = env.reset()
    start = td[keys.ADJACENCY].clone()
    done = torch.zeros(4, dtype=torch.bool)
    for _ in range(300):
        td = env.step(policy(td))["next"]
        done |= td["terminated"].squeeze(-1)
        live = ~done
        assert (td[keys.ADJACENCY] | ~start)[live].all(), "a link of the start broke"
        if done.all():
            break
    assert done.all()


def test_the_expert_heads_straight_for_the_goal_when_no_link_binds():
    centres = get_task("guided_navigation").env(num_agents=2, batch_size=[1], seed=0).action_centres
    positions = torch.tensor([[[0.0, 0.0], [0.3, 0.0]]])
    goal = torch.tensor([[5.0, 0.0]])  # east of both: the two move side by side
    graph = torch.tensor([[[False, True], [True, False]]])
    action = guided_expert(positions, torch.zeros_like(positions), goal, graph, centres,
                           d_lim=1.0, dt=0.1, kp=4.0, kd=3.0, u_max=3.0)
    east = (centres[:, 0] == centres[:, 0].max()).nonzero().item()
    assert action.tolist() == [[east, east]]


def test_the_expert_slows_an_agent_that_would_cut_its_last_link():
    centres = get_task("guided_navigation").env(num_agents=2, batch_size=[1], seed=0).action_centres
    positions = torch.tensor([[[0.0, 0.0], [0.9, 0.0]]])
    velocities = torch.tensor([[[0.0, 0.0], [0.3, 0.0]]])  # agent 1 already moves away; braking points 0.97 apart
    goal = torch.tensor([[5.0, 0.0]])
    graph = torch.tensor([[[False, True], [True, False]]])
    action = guided_expert(positions, velocities, goal, graph, centres, d_lim=1.0, dt=0.1, kp=4.0, kd=3.0, u_max=3.0)
    east = (centres[:, 0] == centres[:, 0].max()).nonzero().item()
    assert action[0, 1] != east  # it may not keep going east


def test_the_local_law_sends_informed_agents_to_the_goal_and_the_others_to_their_neighbours():
    centres = get_task("guided_navigation").env(num_agents=3, batch_size=[1], seed=0).action_centres
    positions = torch.tensor([[[0.0, 0.0], [0.8, 0.0], [0.0, 0.8]]])
    graph = torch.tensor([[[False, True, True], [True, False, False], [True, False, False]]])
    goal = torch.tensor([[-5.0, 0.0]])
    informed = torch.tensor([[False, True, False]])
    action = local_law(positions, graph, goal, informed, centres)
    west = (centres[:, 0] == centres[:, 0].min()).nonzero().item()
    assert action[0, 1] == west  # informed: towards the goal
    to_mean = centres[action[0, 0]]  # agent 0: towards the mean of (0, 0), (0.8, 0), (0, 0.8)
    assert to_mean[0] > 0 and to_mean[1] > 0


def test_flocking_drags_an_uninformed_agent_along_with_a_moving_neighbour():
    centres = get_task("guided_navigation").env(num_agents=2, batch_size=[1], seed=0).action_centres
    positions = torch.tensor([[[0.0, 0.0], [0.0, 0.3]]])
    velocities = torch.tensor([[[0.0, 0.0], [1.2, 0.0]]])  # the neighbour moves east fast
    graph = torch.tensor([[[False, True], [True, False]]])
    goal = torch.tensor([[0.0, -5.0]])
    uninformed = torch.tensor([[False, False]])
    action = flocking_law(positions, velocities, graph, goal, uninformed, centres)
    assert centres[action[0, 0], 0] > 0  # agent 0 follows east, although the goal lies south
    still = flocking_law(positions, torch.zeros_like(velocities), graph, goal, uninformed, centres)
    assert centres[still[0, 0], 0] == 0  # without motion: cohesion only, no drift east
    informed = flocking_law(positions, torch.zeros_like(velocities), graph, goal, torch.tensor([[True, True]]), centres,
                            goal_weight=3.0)
    assert (centres[informed[0], 1] < 0).all()  # a strong enough goal pull wins over cohesion


@pytest.mark.parametrize("law", ["local", "flocking"])
def test_baselines_read_either_graph_layout_alike(law):
    dense, sparse = _env(neighbours="dense", seed=6), _env(neighbours="sparse", seed=6)
    a, b = dense.reset(), sparse.reset()
    pa, pb = make_policy(law, dense), make_policy(law, sparse)
    for _ in range(6):
        assert torch.equal(pa(a)[keys.ACTION], pb(b)[keys.ACTION])
        a, b = dense.step(a)["next"], sparse.step(b.set(keys.ACTION, a[keys.ACTION]))["next"]


def test_expert_labels_transform_equals_the_envs_labels():
    env = _env()
    td = env.reset()
    for _ in range(3):
        td = env.step(td.set(keys.ACTION, td[keys.EXPERT_ACTION]))["next"]
    labels = ExpertLabels(task="guided_navigation")._call(td.exclude(keys.EXPERT_ACTION))
    assert torch.equal(labels[keys.EXPERT_ACTION], td[keys.EXPERT_ACTION])


def test_dense_and_sparse_layouts_give_the_same_observations_and_labels():
    dense, sparse = _env(neighbours="dense", seed=4), _env(neighbours="sparse", seed=4)
    a, b = dense.reset(), sparse.reset()
    for _ in range(5):
        assert torch.equal(a[keys.OBSERVATION], b[keys.OBSERVATION])
        assert torch.equal(a[keys.EXPERT_ACTION], b[keys.EXPERT_ACTION])
        action = a[keys.EXPERT_ACTION]
        a = dense.step(a.set(keys.ACTION, action))["next"]
        b = sparse.step(b.set(keys.ACTION, action))["next"]


def test_evaluate_runs_the_expert_and_the_local_law():
    rows = evaluate(task="guided_navigation", policies=["centralized", "local"], agents=[K], trials=4, seed=0,
                    progress=False)
    by_policy = {r["policy"]: r for r in rows}
    assert by_policy["centralized"]["convergence_rate"] == 100.0
    assert math.isfinite(by_policy["centralized"]["mean_time"])


def test_a_recorded_episode_keeps_the_goal_and_the_informed_agents():
    env = _env(batch_size=[1], expert_labels=False)
    episodes = run_episodes(env, make_policy("centralized", env), max_steps=5, record=True)
    frame = episodes.frames[-1]
    assert frame[keys.GOAL].shape == (1, 2) and frame[keys.INFORMED].sum() == L


@pytest.mark.parametrize("k", [2, 6])
def test_the_centralized_critic_reads_the_goal_as_one_entry_of_the_swarm(k):
    from swarm_rl.modules.critic import CentralizedCritic, make_critic, state_inputs

    env = _env(num_agents=k)
    task = get_task("guided_navigation")
    critic = CentralizedCritic(inputs=state_inputs(env), points=task.critic_points, swarm=task.swarm_state, hidden=[8])
    assert critic.mlp[0].in_features == k * (2 + 2 + 1) + 2  # positions, velocities, informed; the goal
    assert make_critic(critic)(env.reset())["state_value"].shape == (B, 1)
    if k != 2:  # at K = 2 a goal [2] looks like one value per agent: hence the declared swarm entries
        with pytest.raises(ValueError, match="'goal' of shape \\(2,\\) is not per agent"):
            CentralizedCritic(inputs=state_inputs(env), hidden=[8])


def test_expert_labels_on_the_sparse_layout_read_the_neighbour_lists():
    env = _env(neighbours="sparse", seed=3)
    td = env.reset()
    labels = ExpertLabels(task="guided_navigation", neighbours="sparse")._call(td.exclude(keys.EXPERT_ACTION))
    assert torch.equal(labels[keys.EXPERT_ACTION], td[keys.EXPERT_ACTION])


def test_a_checkpoint_trained_with_more_informed_agents_exports(tmp_path):
    from pathlib import Path

    from swarm_rl.export import export_agent
    from swarm_rl.io import checkpoint as ckpt

    payload = ckpt.load(Path(__file__).resolve().parents[1] / "checkpoints" / "guided_navigation_n25.pt")
    payload["config"]["env"]["params"] = {"informed": 3}
    path = ckpt.save_atomic(payload, tmp_path / "three.pt")
    _, meta = export_agent(path, tmp_path / "agent.pt")
    assert meta.is_file()
