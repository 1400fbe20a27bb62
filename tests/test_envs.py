import functools

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import ParallelEnv, SerialEnv
from torchrl.envs.utils import check_env_specs

from swarm_rl import keys
from swarm_rl.tasks import ParticleAssignmentEnv, RendezvousEnv
from swarm_rl.tasks import make_env, make_policy
from swarm_rl.envs.starts import sample_disc, sample_patch
from swarm_rl.core.geometry import is_connected, pairwise_squared_distances, visibility
from swarm_rl.evaluation import run_episodes

B, K = 3, 5
ENVS = [RendezvousEnv, ParticleAssignmentEnv]


def _random_actions(env, gen) -> torch.Tensor:
    return torch.randint(env.num_bins, (*env.batch_size, env.num_agents), generator=gen)


def _rollout(env, steps: int, seed: int = 0) -> list[TensorDict]:
    gen = torch.Generator().manual_seed(seed)
    td, out = env.reset(), []
    for _ in range(steps):
        td = env.step(td.set(keys.ACTION, _random_actions(env, gen)))
        out.append(td.clone())
        td = td["next"]
    return out


def _assert_finite(td: TensorDict) -> None:
    for key, value in td.items(include_nested=True, leaves_only=True):
        if value.is_floating_point():
            assert torch.isfinite(value).all(), key


@pytest.mark.parametrize("cls", ENVS)
def test_check_env_specs_alone(cls):
    check_env_specs(cls(num_agents=K, batch_size=[B], seed=0))


@pytest.mark.parametrize("cls", ENVS)
def test_check_env_specs_without_expert_labels(cls):
    env = cls(num_agents=K, batch_size=[B], seed=0, expert_labels=False)
    check_env_specs(env)
    assert keys.EXPERT_ACTION not in env.reset().keys(True)


@pytest.mark.slow
@pytest.mark.parametrize("cls", ENVS)
@pytest.mark.parametrize("wrapper", [SerialEnv, ParallelEnv])
def test_check_env_specs_inside_batched_envs(cls, wrapper):
    env = wrapper(2, functools.partial(cls, num_agents=K, batch_size=[B], seed=0))
    try:
        check_env_specs(env)
        td = env.rollout(3)
        assert td[keys.OBSERVATION].shape[:4] == (2, B, 3, K)
        _assert_finite(td)
    finally:
        env.close()


@pytest.mark.parametrize("cls", ENVS)
def test_shapes_use_distinct_sizes(cls):
    env = cls(num_agents=K, batch_size=[B], seed=0)
    td = env.reset()
    p = env.num_bins
    assert td[keys.OBSERVATION].shape == (B, K, p if cls is RendezvousEnv else 3 * p)
    assert td[keys.ADJACENCY].shape == (B, K, K)
    assert td[keys.NEIGHBOUR_BINS].shape == (B, K, K)
    assert td[keys.EXPERT_ACTION].shape == (B, K)
    assert td[keys.POSITIONS].shape == (B, K, 2)
    nxt = env.step(td.set(keys.ACTION, torch.zeros(B, K, dtype=torch.long)))["next"]
    assert nxt[keys.REWARD].shape == (B, K, 1)


@pytest.mark.parametrize("cls", ENVS)
def test_partial_reset_keeps_other_rows_bit_identical(cls):
    env = cls(num_agents=K, batch_size=[B], seed=0)
    td = _rollout(env, 4)[-1]["next"]
    before = td.clone()
    mask = torch.tensor([[True], [False], [True]])
    after = env.reset(td.clone().set(keys.RESET, mask))
    for key in before.keys(True, True):
        if key in after.keys(True, True):
            assert torch.equal(after[key][1], before[key][1]), key
    assert after[keys.STEP_COUNT].squeeze(-1).tolist() == [0, 4, 0]
    assert not torch.equal(after[keys.POSITIONS][0], before[keys.POSITIONS][0])
    # the simulation continues from the kept row's state
    nxt = env.step(after.set(keys.ACTION, torch.zeros(B, K, dtype=torch.long)))["next"]
    assert nxt[keys.STEP_COUNT].squeeze(-1).tolist() == [1, 5, 1]


@pytest.mark.parametrize("cls", ENVS)
def test_same_seed_same_rollout_other_seed_differs(cls):
    a = _rollout(cls(num_agents=K, batch_size=[B], seed=7), 5)
    b = _rollout(cls(num_agents=K, batch_size=[B], seed=7), 5)
    c = _rollout(cls(num_agents=K, batch_size=[B], seed=8), 5)
    assert all((x == y).all() for x, y in zip(a, b))
    assert not torch.equal(a[0][keys.POSITIONS], c[0][keys.POSITIONS])


@pytest.mark.parametrize("cls", ENVS)
def test_set_seed_restarts_the_sequence(cls):
    env = cls(num_agents=K, batch_size=[B], seed=1)
    first = env.reset()[keys.POSITIONS]
    env.set_seed(1)
    assert torch.equal(env.reset()[keys.POSITIONS], first)


@pytest.mark.parametrize("cls", ENVS)
def test_batch_equals_envs_stepped_one_by_one(cls):
    batched = cls(num_agents=K, batch_size=[B], seed=0)
    start = batched.reset()
    state = start.select(keys.STATE)
    gen = torch.Generator().manual_seed(0)
    actions = [_random_actions(batched, gen) for _ in range(6)]
    td = start
    outs = []
    for a in actions:
        td = batched.step(td.set(keys.ACTION, a))
        outs.append(td["next"].clone())
        td = td["next"]
    for b in range(B):
        single = cls(num_agents=K, batch_size=[1], seed=123)
        td = single.reset(state[b : b + 1].clone(), set_state=True)
        for a, out in zip(actions, outs):
            td = single.step(td.set(keys.ACTION, a[b : b + 1]))["next"]
            for key in out.keys(True, True):
                assert torch.equal(td[key][0], out[key][b]), key


@pytest.mark.parametrize("cls", ENVS)
def test_initial_states_are_connected_and_not_done(cls):
    env = cls(num_agents=8, batch_size=[16], seed=3)
    td = env.reset()
    assert is_connected(td[keys.ADJACENCY]).all()
    assert not td["done"].any()
    if cls is RendezvousEnv:
        assert (td[keys.DIAMETER] > env.eps).all()
    else:
        targets = td[keys.TARGETS]
        assert is_connected(visibility(pairwise_squared_distances(targets), env.d_lim, exclude_self=True)).all()
        assert (td[keys.OBSERVATION][..., env.num_bins :].sum((-2, -1)) > 0).all()
        assert (td[keys.NUM_COVERED] < env.num_agents).all()


def test_initial_density_is_the_same_for_every_k():
    radii = [RendezvousEnv(num_agents=k, seed=0).swarm_radius for k in (10, 40, 160)]
    densities = [k / r**2 for k, r in zip((10, 40, 160), radii)]
    assert max(densities) == pytest.approx(min(densities))


def test_patch_is_a_connected_subset_of_the_pool_grown_through_visibility():
    gen = torch.Generator().manual_seed(0)
    pool = sample_disc((64, 40), 2.0, gen, "cpu")
    patch = sample_patch(pool, 7, 1.0, gen)
    assert patch.shape == (64, 7, 2)
    assert torch.allclose(patch.mean(-2), torch.zeros(64, 2), atol=1e-6)
    visible = visibility(pairwise_squared_distances(patch), 1.0, exclude_self=True)
    pool_connected = is_connected(visibility(pairwise_squared_distances(pool), 1.0, exclude_self=True))
    assert pool_connected.sum() > 32
    assert is_connected(visible)[pool_connected].all()
    for b in range(8):  # the patch is 7 distinct pool points, translated
        shape = patch[b] - patch[b, :1]
        matches = [pairwise_squared_distances(shape + pool[b, c], pool[b]).amin(-1).amax() < 1e-10
                   for c in range(40)]
        assert any(matches)
        assert torch.pdist(patch[b]).min() > 0
    with pytest.raises(ValueError, match="patch size"):
        sample_patch(pool, 41, 1.0, gen)


def test_a_patch_larger_than_its_component_takes_other_points_and_is_rejected_as_a_start():
    near = torch.tensor([[0.0, 0.0], [0.5, 0.0], [0.0, 0.5]])
    pool = torch.cat([near, near + 10.0]).expand(16, 6, 2).contiguous()  # two 3-point islands
    patch = sample_patch(pool, 5, 1.0, torch.Generator().manual_seed(0))
    assert patch.shape == (16, 5, 2)
    assert not is_connected(visibility(pairwise_squared_distances(patch), 1.0, exclude_self=True)).any()


def test_patch_starts_are_connected_swarms_wider_than_the_k_agent_disc():
    env = RendezvousEnv(num_agents=10, batch_size=[200], seed=0, patch_of=100)
    td = env.reset()
    assert td[keys.POSITIONS].shape == (200, 10, 2)
    assert is_connected(td[keys.ADJACENCY]).all()
    assert (td[keys.DIAMETER] > env.eps).all()
    # a patch of the 100-agent swarm is wider than the 10-agent disc but far narrower than the pool
    uniform = RendezvousEnv(num_agents=10, batch_size=[200], seed=0).reset()
    assert td[keys.DIAMETER].mean() > uniform[keys.DIAMETER].mean()
    assert td[keys.DIAMETER].max() < 2 * RendezvousEnv(num_agents=100, seed=0).swarm_radius
    # same seed, same starts; and the env still resets deterministically row by row
    again = RendezvousEnv(num_agents=10, batch_size=[200], seed=0, patch_of=100).reset()
    assert torch.equal(td[keys.POSITIONS], again[keys.POSITIONS])


@pytest.mark.parametrize("cls", ENVS)
@pytest.mark.parametrize("layout", ["collapsed", "coincident_pairs"])
def test_outputs_are_finite_for_coincident_and_collapsed_swarms(cls, layout):
    env = cls(num_agents=K, batch_size=[B], seed=0)
    td = env.reset()
    if layout == "collapsed":
        positions = torch.full((B, K, 2), 0.3)
    else:
        positions = td[keys.POSITIONS].clone()
        positions[:, 1] = positions[:, 0]
        positions[:, 3] = positions[:, 2]
    td = env.reset(td.set(keys.POSITIONS, positions), set_state=True)
    _assert_finite(td)
    if layout == "collapsed":
        assert torch.equal(td[keys.OBSERVATION][..., 0], torch.full((B, K), K - 1.0))
    gen = torch.Generator().manual_seed(0)
    for _ in range(4):
        td = env.step(td.set(keys.ACTION, _random_actions(env, gen)))
        _assert_finite(td)
        td = td["next"]


def test_rendezvous_terminates_when_diameter_within_eps_and_truncates_at_horizon():
    env = RendezvousEnv(num_agents=K, batch_size=[2], horizon=3, seed=0)
    td = env.reset()
    positions = td[keys.POSITIONS].clone()
    positions[0] = 0.1 * positions[0] / positions[0].norm(dim=-1).max()  # diameter <= 0.2
    td = env.reset(td.set(keys.POSITIONS, positions), set_state=True)
    hold = torch.zeros(2, K, dtype=torch.long)
    flags = []
    for _ in range(3):
        td = env.step(td.set(keys.ACTION, hold))["next"]
        flags.append((td["terminated"].squeeze(-1).tolist(), td["truncated"].squeeze(-1).tolist()))
    assert flags[0] == ([True, False], [False, False])
    assert flags[2] == ([True, False], [True, True])
    assert td[keys.REWARD][0].eq(0).all() and td[keys.REWARD][1].eq(-1).all()


def test_with_goal_hold_an_episode_ends_only_after_the_goal_held_that_many_more_steps():
    env = RendezvousEnv(num_agents=K, batch_size=[3], goal_hold=2, seed=0)
    td = env.reset()
    positions = td[keys.POSITIONS].clone()
    velocities = torch.zeros_like(positions)
    met = 0.1 * positions[0] / positions[0].norm(dim=-1).max()  # diameter <= 0.2
    positions[0] = positions[1] = met
    velocities[1, :, 0] = 50.0 * met[:, 0]  # swarm 1 flies apart: its goal breaks
    state = td.set(keys.POSITIONS, positions).set(keys.VELOCITIES, velocities)
    td = env.reset(state, set_state=True)
    assert td[keys.GOAL_STEPS].squeeze(-1).tolist() == [1, 1, 0] and not td["done"].any()
    stay = torch.zeros(3, K, dtype=torch.long)
    counts, ended = [], []
    for _ in range(3):
        td = env.step(td.set(keys.ACTION, stay))["next"]
        counts.append(td[keys.GOAL_STEPS].squeeze(-1).tolist())
        ended.append(td["terminated"].squeeze(-1).tolist())
    assert [c[0] for c in counts] == [2, 3, 4] and [e[0] for e in ended] == [False, True, True]
    assert counts[-1][1] == 0 and not any(e[1] for e in ended)
    assert not any(e[2] for e in ended)
    assert keys.GOAL_STEPS not in RendezvousEnv(num_agents=K, seed=0).reset().keys()


def test_goal_hold_must_be_a_non_negative_integer():
    with pytest.raises(ValueError, match="goal_hold"):
        RendezvousEnv(num_agents=K, goal_hold=-1)


def test_particle_assignment_counts_covered_and_uncovered_targets():
    env = ParticleAssignmentEnv(num_agents=2, batch_size=[1], seed=0)
    state = TensorDict({
        keys.POSITIONS: torch.tensor([[[0.0, 0.0], [0.5, 0.0]]]),
        keys.TARGETS: torch.tensor([[[0.1, 0.0], [0.0, 0.9]]]),  # covered (by agent 0), uncovered
    }, batch_size=[1])
    td = env.reset(state, set_state=True)
    p = env.num_bins
    obs = td[keys.OBSERVATION][0]
    assert td[keys.NUM_COVERED].item() == 1
    # agent 0: neighbour at angle 0 (bin 1); covered target inside r_in (bin 0); uncovered at 90 deg (bin 3)
    assert obs[0, :p].nonzero().squeeze(-1).tolist() == [1]
    assert obs[0, p : 2 * p].nonzero().squeeze(-1).tolist() == [0]
    assert obs[0, 2 * p :].nonzero().squeeze(-1).tolist() == [3]


@pytest.mark.parametrize(
    ("task", "k"), [("rendezvous", 10), ("rendezvous", 20), ("particle_assignment", 5), ("particle_assignment", 10)]
)
def test_centralized_expert_always_reaches_the_goal(task, k):
    env = make_env(task, num_agents=k, batch_size=[25], seed=0, expert_labels=False)
    episodes = run_episodes(env, make_policy("centralized", env))
    assert episodes.success.all()


def test_expert_labels_match_the_centralized_policy():
    env = RendezvousEnv(num_agents=K, batch_size=[B], seed=0)
    td = env.reset()
    labels = td[keys.EXPERT_ACTION].clone()
    assert torch.equal(make_policy("centralized", env)(td)[keys.ACTION], labels)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"num_agents": 1}, "num_agents"),
        ({"num_agents": 0, "cls": ParticleAssignmentEnv}, "num_agents"),
        ({"batch_size": [0]}, "batch_size"),
        ({"batch_size": [2, 2]}, "batch_size"),
        ({"d_lim": 0.0}, "d_lim"),
        ({"d_lim": -1.0}, "d_lim"),
        ({"dt": 0.0}, "dt"),
        ({"dt": float("nan")}, "dt"),
        ({"r_in": 0.0}, "r_in"),
        ({"r_in": 1.0}, "r_in"),
        ({"r_in": 1.5}, "r_in"),
        ({"horizon": 0}, "horizon"),
        ({"num_sectors": 0}, "num_sectors"),
        ({"eps": -0.1}, "eps"),
        ({"patch_of": 5}, "patch_of"),
        ({"patch_of": 3}, "patch_of"),
        ({"patch_of": 20.0}, "patch_of"),
        ({"start": "hexagon"}, "start"),
    ],
)
def test_bad_parameters_raise_value_error_naming_the_field(kwargs, field):
    kwargs = dict(kwargs)
    cls = kwargs.pop("cls", RendezvousEnv)
    kwargs.setdefault("num_agents", K)
    with pytest.raises(ValueError, match=field):
        cls(**kwargs)


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_reset_rejects_non_finite_positions(bad):
    env = RendezvousEnv(num_agents=K, batch_size=[B], seed=0)
    td = env.reset()
    positions = td[keys.POSITIONS].clone()
    positions[1, 2, 0] = bad
    with pytest.raises(ValueError, match="positions"):
        env.reset(td.set(keys.POSITIONS, positions), set_state=True)


@pytest.mark.parametrize(
    ("action", "message"),
    [
        (torch.full((B, K), 9), "lie in"),
        (torch.full((B, K), -1), "lie in"),
        (torch.zeros(B, K), "integer"),
        (torch.zeros(B, K, 1, dtype=torch.long), "shape"),
    ],
)
def test_step_rejects_actions_outside_the_spec(action, message):
    env = RendezvousEnv(num_agents=K, batch_size=[B], seed=0)
    td = env.reset()
    with pytest.raises(ValueError, match=message):
        env.step(td.set(keys.ACTION, action))


def test_unknown_task_is_a_value_error():
    with pytest.raises(ValueError, match="task"):
        make_env("flocking", num_agents=K)
