"""The composable transforms: specs, batched envs, replay buffers, equality with the envs."""

import functools

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Composite, LazyTensorStorage, TensorDictReplayBuffer, Unbounded
from torchrl.envs import Compose, EnvBase, ParallelEnv, SerialEnv, StepCounter, TransformedEnv
from torchrl.envs.utils import check_env_specs

from swarm_rl import keys
from swarm_rl.core.records import BinGeometry
from swarm_rl.tasks import make_env
from swarm_rl.core.blocks import BLOCKS
from swarm_rl.transforms import AgentFailure, ExpertLabels, NeighbourGraph, PreviousAction

B, K = 3, 5

TRANSFORMS = {
    "graph": lambda: NeighbourGraph(),
    "graph_noisy": lambda: NeighbourGraph(noise=0.05, seed=1),
    "graph_reduced": lambda: NeighbourGraph(geometry=BinGeometry(d_lim=0.6)),
    "labels": lambda: ExpertLabels(task="rendezvous"),
    "failure": lambda: AgentFailure(fraction=0.4, at_step=2, seed=3),
    "previous_action": lambda: PreviousAction(),
    "blocks": lambda: Compose(NeighbourGraph(blocks=BLOCKS), PreviousAction()),
}


def _composed(seed=0):
    return Compose(AgentFailure(fraction=0.4, at_step=1, seed=seed), NeighbourGraph(noise=0.05, seed=seed),
                   ExpertLabels(task="rendezvous"))


def _env(transform, *, task="rendezvous", batch=B, labels=True, seed=0):
    return TransformedEnv(make_env(task, num_agents=K, batch_size=[batch], seed=seed, expert_labels=labels), transform)


def _worker(seed):
    return _env(_composed(seed), seed=seed)


def _finite(td: TensorDict) -> None:
    for key, value in td.items(include_nested=True, leaves_only=True):
        if value.is_floating_point():
            assert torch.isfinite(value).all(), key


@pytest.mark.parametrize("name", sorted(TRANSFORMS))
def test_each_transform_passes_check_env_specs_alone(name):
    env = _env(TRANSFORMS[name]())
    check_env_specs(env)
    _finite(env.rollout(4, break_when_any_done=False))


def test_expert_labels_pass_check_env_specs_on_particle_assignment():
    check_env_specs(_env(ExpertLabels(task="particle_assignment"), task="particle_assignment", labels=False))


def test_composed_transforms_pass_check_env_specs():
    env = _env(_composed())
    check_env_specs(env)
    td = env.rollout(5, break_when_any_done=False)
    assert td[keys.RELATIVE_POSITIONS].shape == (B, 5, K, K, 2)
    assert td[keys.FAILED].shape == (B, 5, K)


@pytest.mark.slow
@pytest.mark.parametrize("wrapper", [SerialEnv, ParallelEnv])
def test_transforms_work_inside_batched_envs(wrapper):
    env = wrapper(2, [functools.partial(_worker, 0), functools.partial(_worker, 1)])
    try:
        check_env_specs(env)
        td = env.rollout(4, break_when_any_done=False)
        assert td[keys.NEIGHBOUR_BINS].shape == (2, B, 4, K, K)
        _finite(td)
        failed = td[keys.FAILED]  # [2, B, T, K]: 2 of 5 agents fail at step 1, in every worker
        started = td[keys.STEP_COUNT].squeeze(-1) >= 1  # (an episode that ends restarts at step 0)
        assert torch.equal(failed.sum(-1), torch.where(started, 2, 0))
        moved = (td[("next", *keys.POSITIONS)] - td[keys.POSITIONS]).norm(dim=-1)
        assert (moved[failed] == 0).all()
        assert not torch.equal(failed[0], failed[1])  # workers with their own seeds draw their own faults
    finally:
        env.close()


def test_transforms_work_outside_a_batched_env():
    base = SerialEnv(2, functools.partial(make_env, "rendezvous", num_agents=K, batch_size=[B], seed=0))
    env = TransformedEnv(base, _composed())
    try:
        check_env_specs(env)
        assert env.rollout(3, break_when_any_done=False)[keys.FAILED].shape == (2, B, 3, K)
    finally:
        env.close()


def test_transformed_rollouts_round_trip_through_a_replay_buffer():
    td = _env(_composed()).rollout(4, break_when_any_done=False).reshape(-1)
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(100), batch_size=5)
    buffer.extend(td)
    assert len(buffer) == B * 4
    stored = buffer[torch.arange(len(td))]
    for key in (keys.NEIGHBOUR_BINS, keys.RELATIVE_POSITIONS, keys.FAILURE_STEP, keys.EXPERT_ACTION):
        assert torch.equal(stored.get(key), td.get(key)), key
    assert buffer.sample().batch_size == (5,)


@pytest.mark.parametrize("task", ["rendezvous", "particle_assignment"])
def test_neighbour_graph_and_labels_equal_what_the_env_emits(task):
    env = make_env(task, num_agents=K, batch_size=[B], seed=4)
    td = env.rollout(6, break_when_any_done=False)
    graph = NeighbourGraph(observation_key=("agents", "agent_counts"))
    out = graph.graph(td[keys.POSITIONS])
    assert torch.equal(out[keys.ADJACENCY], td[keys.ADJACENCY])
    assert torch.equal(out[keys.NEIGHBOUR_BINS], td[keys.NEIGHBOUR_BINS])
    assert torch.equal(out[("agents", "agent_counts")], td[keys.OBSERVATION][..., : env.num_bins])
    labels = ExpertLabels(task=task)._call(td.exclude(keys.EXPERT_ACTION))
    assert torch.equal(labels[keys.EXPERT_ACTION], td[keys.EXPERT_ACTION])


def test_reduced_visibility_only_drops_far_neighbours():
    env = make_env("rendezvous", num_agents=K, batch_size=[B], seed=2)
    td = env.reset()
    near = NeighbourGraph(geometry=BinGeometry(d_lim=0.5)).graph(td[keys.POSITIONS])
    distance = torch.cdist(td[keys.POSITIONS], td[keys.POSITIONS])
    assert torch.equal(near[keys.ADJACENCY], td[keys.ADJACENCY] & (distance <= 0.5))
    kept = near[keys.ADJACENCY]
    assert torch.equal(near[keys.NEIGHBOUR_BINS][kept], td[keys.NEIGHBOUR_BINS][kept])


class _WalkEnv(EnvBase):
    """A minimal multi-agent env of someone else: positions under ("agents", "position")."""

    def __init__(self, k=4, batch=2):
        super().__init__(batch_size=[batch])
        self.k = k
        agents = Composite(position=Unbounded(shape=(k, 2)), shape=(k,))
        self.full_observation_spec_unbatched = Composite(agents=agents)
        self.full_action_spec_unbatched = Composite(agents=Composite(move=Unbounded(shape=(k, 2)), shape=(k,)))
        self.full_reward_spec_unbatched = Composite(reward=Unbounded(shape=(1,)))

    def _reset(self, td):
        position = torch.randn(*self.batch_size, self.k, 2, generator=self.rng) * 0.5
        self._position = position
        return TensorDict({"agents": self._agents()}, batch_size=self.batch_size)

    def _agents(self):
        return TensorDict({"position": self._position}, batch_size=[*self.batch_size, self.k])

    def _step(self, td):
        self._position = self._position + 0.1 * td["agents", "move"].clamp(-1, 1)
        return TensorDict(
            {"agents": self._agents(), "reward": torch.zeros(*self.batch_size, 1),
             "done": torch.zeros(*self.batch_size, 1, dtype=torch.bool)},
            batch_size=self.batch_size,
        )

    def _set_seed(self, seed):
        self.rng = torch.Generator().manual_seed(seed or 0)


def test_transforms_drop_into_another_multi_agent_env():
    position = ("agents", "position")
    env = TransformedEnv(_WalkEnv(), Compose(
        NeighbourGraph(positions_key=position),
        ExpertLabels(task="rendezvous", positions_key=position),
    ))
    env.set_seed(0)
    check_env_specs(env)
    td = env.rollout(3)
    assert td[keys.OBSERVATION].shape == (2, 3, 4, 9)
    assert torch.equal(td[keys.OBSERVATION].sum(-1), td[keys.ADJACENCY].sum(-1).float())


def test_agent_failure_holds_failed_agents_of_another_env():
    env = TransformedEnv(_WalkEnv(k=6, batch=3), Compose(
        StepCounter(), AgentFailure(fraction=0.5, at_step=0, seed=2, action_key=("agents", "move"))))
    env.set_seed(0)
    check_env_specs(env)
    td = env.rollout(5)  # random moves
    failed = td[keys.FAILED]
    moved = (td["next", "agents", "position"] - td["agents", "position"]).norm(dim=-1)
    assert failed.sum(-1).eq(3).all()
    assert (moved[failed] == 0).all() and (moved[~failed] > 0).all()


def test_transform_arguments_are_validated_naming_the_field():
    with pytest.raises(ValueError, match="r_in"):
        NeighbourGraph(geometry=BinGeometry(d_lim=0.1, r_in=0.2))
    with pytest.raises(ValueError, match="noise"):
        NeighbourGraph(noise=-1.0)
    with pytest.raises(ValueError, match="task"):
        ExpertLabels(task="flocking")
    with pytest.raises(ValueError, match="fraction"):
        AgentFailure(fraction=1.0)
    with pytest.raises(KeyError, match="positions_key"):
        TransformedEnv(_WalkEnv(), NeighbourGraph()).observation_spec


def test_previous_action_gives_any_env_the_observation_blocks_the_env_emits():
    """PreviousAction + NeighbourGraph(blocks=...) on an env without blocks rebuild, step by
    step and through a partial reset, the observation of the env made with ``observe``."""
    plain = _env(Compose(NeighbourGraph(blocks=BLOCKS), PreviousAction()), labels=False, seed=4)
    native = make_env("rendezvous", num_agents=K, batch_size=[B], seed=4, expert_labels=False, observe=BLOCKS)
    td_plain, td_native = plain.reset(), native.reset()
    assert torch.equal(td_plain[keys.OBSERVATION], td_native[keys.OBSERVATION])
    generator = torch.Generator().manual_seed(0)
    for _ in range(3):
        action = torch.randint(0, native.num_bins, (B, K), generator=generator)
        td_plain = plain.step(td_plain.set(keys.ACTION, action))["next"]
        td_native = native.step(td_native.set(keys.ACTION, action))["next"]
        assert torch.equal(td_plain[keys.OBSERVATION], td_native[keys.OBSERVATION])
        assert torch.equal(td_plain[keys.PREVIOUS_ACTION], action)
    mask = torch.tensor([True, False, False]).reshape(B, 1)
    td_plain = plain.reset(td_plain.set(keys.RESET, mask))
    assert torch.equal(td_plain[keys.PREVIOUS_ACTION][0], torch.zeros(K, dtype=torch.int64))
    assert torch.equal(td_plain[keys.PREVIOUS_ACTION][1:], action[1:])


def test_previous_action_rejects_forces():
    env = _env(PreviousAction(), labels=False)
    with pytest.raises(ValueError, match="discrete actions"):
        env.transform.inv(env.reset().set(keys.ACTION, torch.zeros(B, K, 2)))
