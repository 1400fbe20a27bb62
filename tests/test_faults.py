"""Fault injection: zero faults change nothing, and each fault does what it says."""

import pytest
import torch
from torchrl.envs import Compose, TransformedEnv
from torchrl.envs.utils import step_mdp

from swarm_rl import keys
from swarm_rl.core.records import BinGeometry
from swarm_rl.cli import main
from swarm_rl.tasks import make_env, make_policy
from swarm_rl.evaluation.policies import load_learned_policy
from swarm_rl.io.checkpoint import load, observed_blocks
from swarm_rl.modules import MessageChannel, route
from swarm_rl.transforms import AgentFailure, Faults, NeighbourGraph

B, K, P, N = 3, 5, 9, 4
CHECKPOINT = "checkpoints/rendezvous_n25.pt"
OBSERVE = observed_blocks(load(CHECKPOINT))  # the shipped policy's observation blocks
RECORDED = (keys.ACTION, keys.POSITIONS, keys.OBSERVATION, keys.NEIGHBOUR_BINS, keys.FAILED,
            ("next", *keys.MESSAGE), ("next", *keys.POSITIONS), ("next", *keys.VELOCITIES))


def _trajectory(env, policy, steps=15):
    td, out = env.reset(), []
    with torch.no_grad():
        for _ in range(steps):
            td = env.step(policy(td))
            out.append(td.select(*RECORDED, strict=False).clone())
            td = step_mdp(td, keep_other=True)
    return torch.stack(out, dim=1)


def _env(seed=3, k=K):
    return make_env("rendezvous", num_agents=k, batch_size=[B], seed=seed, observe=OBSERVE)


def _untrained(env, channel=None):
    from swarm_rl.modules.policy import DistributedPolicyNet, make_actor

    torch.manual_seed(2)
    net = DistributedPolicyNet(obs_dim=env.observation_dim, num_bins=P, comm_size=4, hidden=[8],
                               block_scales=env.observation_scales)
    return make_actor(net, channel=channel)


@pytest.mark.parametrize("observe", [OBSERVE, ["agent_ranges", "previous_action"]], ids=["shipped", "blocks"])
def test_zero_faults_give_exactly_the_fault_free_rollout(observe):
    """The fault view (NeighbourGraph) rebuilds the env's whole observation, further blocks too."""
    def policy(env, channel=None):
        if observe == OBSERVE:
            return load_learned_policy(CHECKPOINT, env, channel=channel)
        return _untrained(env, channel)

    make = lambda: make_env("rendezvous", num_agents=K, batch_size=[B], seed=3, observe=observe)  # noqa: E731
    env = make()
    clean = _trajectory(env, policy(env))
    zero = TransformedEnv(make(), Compose(AgentFailure(fraction=0.0), NeighbourGraph(noise=0.0, blocks=observe)))
    faulty = _trajectory(zero, policy(zero, MessageChannel(dropout=0.0, noise=0.0)))
    for key in (keys.ACTION, keys.POSITIONS, ("next", *keys.MESSAGE), keys.OBSERVATION):
        assert torch.equal(faulty.get(key), clean.get(key)), key
    assert not faulty.get(keys.FAILED).any()
    assert Faults().apply(env) is env and Faults().channel() is None


def test_dropout_one_delivers_nothing_like_the_n0_channel():
    env = _env()
    policy = load_learned_policy(CHECKPOINT, env, channel=MessageChannel(dropout=1.0))
    rollout = _trajectory(env, policy)
    inflow = rollout.get(("next", *keys.MESSAGE))
    assert inflow.shape[-2:] == (P, 25) and not inflow.any()
    out = torch.randn(B, K, P, 0)
    bins = env.reset()[keys.NEIGHBOUR_BINS]
    assert torch.equal(MessageChannel(dropout=1.0)(torch.randn(B, K, P, N), bins, reduce="sum", self_messages=False),
                       torch.zeros(B, K, N))
    assert route(out, bins).shape == (B, K, P, 0)


def test_dropout_loses_the_configured_fraction_of_links():
    bins = torch.zeros(400, K, K, dtype=torch.int64)  # everyone in everyone's bin 0
    delivered = MessageChannel(dropout=0.3, seed=1).delivered(bins, None)
    assert abs(delivered.float().mean().item() - 0.7) < 0.01


def test_message_noise_has_the_configured_standard_deviation():
    # two agents that see each other, one message per bin: noise is not averaged away
    bins = torch.tensor([[9, 1], [5, 9]]).expand(5000, 2, 2)
    message = torch.randn(5000, 2, P, N, generator=torch.Generator().manual_seed(0))
    clean = route(message, bins)
    noisy = MessageChannel(noise=0.3, seed=2)(message, bins, reduce="mean", self_messages=False)
    delta = torch.cat([(noisy - clean)[:, 0, 1], (noisy - clean)[:, 1, 5]])  # the bins that receive
    assert abs(delta.std().item() - 0.3) < 0.005 and abs(delta.mean().item()) < 0.005
    empty = torch.ones(P, dtype=torch.bool)
    empty[[1, 5]] = False
    assert not noisy[:, :, empty].any()  # nothing arrives where nobody is


def test_observation_noise_has_the_configured_standard_deviation():
    positions = torch.randn(200, 20, 2)
    out = NeighbourGraph(noise=0.1, geometry=BinGeometry(d_lim=1.0), seed=5).graph(positions)
    exact = positions.unsqueeze(-3) - positions.unsqueeze(-2)
    delta = out[keys.RELATIVE_POSITIONS] - exact
    assert abs(delta.std().item() - 0.1) < 0.002
    assert torch.equal(out[keys.ADJACENCY], (out[keys.RELATIVE_POSITIONS].norm(dim=-1) <= 1.0) & ~torch.eye(20, dtype=torch.bool))


def test_failed_agents_never_move_after_failing_and_go_silent():
    env = TransformedEnv(_env(k=10), AgentFailure(fraction=0.3, at_step=4, seed=7))
    rollout = _trajectory(env, load_learned_policy(CHECKPOINT, env), steps=20)
    failed = rollout.get(keys.FAILED)  # [B, T, K], as of each step's input
    assert torch.equal(failed.sum(-1)[:, 4:], torch.full((B, 16), 3))
    assert not failed[:, :4].any()
    moved = (rollout.get(("next", *keys.POSITIONS)) - rollout.get(keys.POSITIONS)).norm(dim=-1)
    assert (moved[failed] == 0).all() and (moved[~failed] > 0).any()
    assert (rollout.get(("next", *keys.VELOCITIES))[failed] == 0).all()
    bins = rollout.get(keys.NEIGHBOUR_BINS)[:, 10]
    silent = failed[:, 10]
    out = torch.randn(B, 10, P, N)
    out_silenced = torch.where(silent[..., None, None], torch.randn(B, 10, P, N), out)
    channel = MessageChannel()
    a = channel(out, bins, reduce="mean", self_messages=False, silent=silent)
    b = channel(out_silenced, bins, reduce="mean", self_messages=False, silent=silent)
    assert torch.equal(a, b)  # what a failed agent would send reaches nobody


def test_rendezvous_goal_leaves_failed_agents_out():
    env = make_env("rendezvous", num_agents=4, batch_size=[2], seed=0)
    positions = torch.tensor([[0.0, 0.0], [0.1, 0.0], [0.0, 0.1], [0.9, 0.0]]).expand(2, 4, 2)
    td = env.reset(env.reset().set(keys.POSITIONS, positions.clone()), set_state=True)
    never = torch.iinfo(torch.int64).max
    td.set(keys.ACTION, torch.zeros(2, 4, dtype=torch.long))
    td.set(keys.FAILURE_STEP, torch.tensor([[never, never, never, 0], [never] * 4]))
    out = env.step(td)["next"]  # swarm 0: the far agent has failed; swarm 1: it has not
    assert out[keys.TERMINATED].reshape(-1).tolist() == [True, False]
    assert out[keys.DIAMETER].reshape(-1)[0] < 0.2 < out[keys.DIAMETER].reshape(-1)[1]


def test_the_expert_plans_for_the_working_agents():
    env = TransformedEnv(_env(k=10), AgentFailure(fraction=0.3, at_step=0, seed=1))
    policy = make_policy("centralized", env)
    td = env.reset()
    from swarm_rl.tasks.rendezvous import rendezvous_expert

    expected = rendezvous_expert(td[keys.POSITIONS], env.action_centres, failed=td[keys.FAILED])
    assert torch.equal(policy(td)[keys.ACTION], expected)
    assert not torch.equal(expected, rendezvous_expert(td[keys.POSITIONS], env.action_centres))


def test_agents_failing_at_the_start_are_left_out_from_the_reset_on():
    env = TransformedEnv(_env(k=10), AgentFailure(fraction=0.3, at_step=0, seed=4))
    td = env.reset()
    from swarm_rl.tasks.rendezvous import rendezvous_expert

    assert td[keys.FAILED].sum(-1).eq(3).all()
    assert torch.equal(td[keys.EXPERT_ACTION], rendezvous_expert(td[keys.POSITIONS], env.action_centres,
                                                                 failed=td[keys.FAILED]))
    partial = env.reset(td.set(keys.RESET, torch.tensor([[True], [False], [False]])))
    assert torch.equal(partial[keys.FAILURE_STEP][1:], td[keys.FAILURE_STEP][1:])  # other rows keep theirs


def test_faults_parse_and_reject_bad_values_naming_the_field():
    faults = Faults.parse(["message_dropout=0.2", "agent_failure=0.1", "failure_step=5"])
    assert faults == Faults(message_dropout=0.2, agent_failure=0.1, failure_step=5)
    for pair, field in [("message_dropout=1.5", "message_dropout"), ("agent_failure=1", "agent_failure"),
                        ("message_noise=-1", "message_noise"), ("failure_step=0.5", "failure_step"),
                        ("loss=0.1", "unknown fault 'loss'"), ("visibility", "NAME=VALUE"),
                        ("failure_step=5", "needs agent_failure")]:
        with pytest.raises(ValueError, match=field):
            Faults.parse([pair])
    pa = make_env("particle_assignment", num_agents=3, batch_size=[1], seed=0)
    with pytest.raises(ValueError, match="observation_noise"):
        Faults(observation_noise=0.1).apply(pa)
    with pytest.raises(ValueError, match="agent_failure"):
        Faults(agent_failure=0.3).apply(pa)
    with pytest.raises(ValueError, match="visibility"):
        Faults(visibility=0.1).apply(_env())


def test_combined_env_faults_apply_every_transform():
    env = Faults(agent_failure=0.4, observation_noise=0.05, visibility=0.8).apply(_env())
    td = env.reset()
    assert td.get(keys.FAILED).shape == (B, K) and td.get(keys.RELATIVE_POSITIONS).shape == (B, K, K, 2)
    visible = td.get(keys.RELATIVE_POSITIONS).square().sum(-1) <= 0.8**2
    assert torch.equal(td.get(keys.ADJACENCY), visible & ~torch.eye(K, dtype=torch.bool))  # the reduced radius


@pytest.mark.slow
def test_cli_evaluates_under_faults(tmp_path, capsys):
    args = ["evaluate", "--policies", f"circumcenter,{CHECKPOINT}", "--agents", "6", "--trials", "2",
            "--fault", "message_dropout=0.5", "--fault", "observation_noise=0.02", "--no-progress",
            "--out", str(tmp_path)]
    assert main(args) == 0
    assert "rendezvous_n25" in capsys.readouterr().out
    assert main(args[:-2] + ["--fault", "drop=1", "--out", str(tmp_path)]) == 2
    assert "unknown fault 'drop'" in capsys.readouterr().err


def test_distributed_laws_read_the_measured_offsets_when_given():
    from swarm_rl.core.geometry import relative_positions
    from swarm_rl.tasks.rendezvous import averaging_law, circumcenter_law

    td = _env(k=8).reset()
    positions, adjacency = td[keys.POSITIONS], td[keys.ADJACENCY]
    centres = _env().action_centres
    exact = relative_positions(positions)
    for law in (circumcenter_law, averaging_law):
        assert torch.equal(law(positions, adjacency, centres, relative=exact), law(positions, adjacency, centres))
        shifted = law(positions, adjacency, centres, relative=exact + 0.3)
        assert not torch.equal(shifted, law(positions, adjacency, centres))
