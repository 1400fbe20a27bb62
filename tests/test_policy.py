import pytest
import torch
from tensordict import TensorDict

from swarm_rl import keys
from swarm_rl.tasks import ParticleAssignmentEnv, RendezvousEnv
from swarm_rl.core.geometry import visible_bins
from swarm_rl.evaluation import run_episodes
from swarm_rl.modules.policy import make_actor
from swarm_rl.modules.policy import DistributedPolicyNet
from swarm_rl.modules.unroll import unroll

B, K, P, N = 3, 5, 9, 4
GEOMETRY = {"d_lim": 1.0, "r_in": 0.2, "num_sectors": 8}


def _net(comm_size=N, aggregate="sum", obs_dim=P, **kwargs):
    torch.manual_seed(0)
    return DistributedPolicyNet(obs_dim=obs_dim, num_bins=P, comm_size=comm_size, aggregate=aggregate,
                                hidden=(16, 16), **kwargs)


def _swarm(seed=0, scale=1.5):
    positions = scale * torch.rand(B, K, 2, generator=torch.Generator().manual_seed(seed))
    view = visible_bins(positions, **GEOMETRY)
    return positions, view.counts, view.bins


@pytest.mark.parametrize("aggregate", ["sum", "concat"])
@pytest.mark.parametrize("input_norm", ["normalized", "raw"])
def test_permuting_agents_permutes_outputs(aggregate, input_norm):
    net = _net(aggregate=aggregate, input_norm=input_norm)
    _, obs, bins = _swarm()
    inflow = torch.randn(B, K, *net.inflow_shape)
    perm = torch.tensor([3, 0, 4, 1, 2])
    logits, nxt = net.step(obs, inflow, bins)
    logits_p, nxt_p = net.step(obs[:, perm], inflow[:, perm], bins[:, perm][:, :, perm])
    torch.testing.assert_close(logits_p, logits[:, perm])
    torch.testing.assert_close(nxt_p, nxt[:, perm])


def test_moving_a_non_neighbour_changes_nothing_at_this_step():
    net = _net()
    positions = torch.tensor([[[0.0, 0.0], [0.6, 0.0], [1.2, 0.0], [3.0, 0.0], [5.0, 0.0]]])
    far, near_one = positions.clone(), positions.clone()
    far[0, 3] = torch.tensor([3.0, 2.0])  # still no neighbour of agent 0 or of its neighbours
    near_one[0, 3] = torch.tensor([0.7, 0.9])  # now a neighbour of agent 1, not of agent 0
    inflow = torch.randn(1, 5, N)
    outs = []
    for pos in (positions, far, near_one):
        view = visible_bins(pos, **GEOMETRY)
        assert not view.visible[0, 0, 3]
        outs.append(net.step(view.counts, inflow, view.bins))
    for out in outs[1:]:
        torch.testing.assert_close(out[0][0, 0], outs[0][0][0, 0])  # agent 0's logits
    torch.testing.assert_close(outs[1][1][0, 0], outs[0][1][0, 0])  # and what it hears next
    assert not torch.allclose(outs[2][1][0, 0], outs[0][1][0, 0])  # unless a neighbour saw it


def _chain_segment(net, steps, perturb=0.0):
    """Agents on a line, 0.6 apart: each sees only its two neighbours."""
    k = 5
    positions = torch.stack([torch.arange(k) * 0.6, torch.zeros(k)], -1).unsqueeze(0)
    view = visible_bins(positions, **GEOMETRY)
    obs = view.counts.unsqueeze(1).repeat(1, steps, 1, 1).clone()
    obs[0, 0, k - 1, 0] += perturb  # a change seen only by the last agent, at the first step
    return TensorDict({
        keys.OBSERVATION: obs.requires_grad_(True),
        keys.NEIGHBOUR_BINS: view.bins.unsqueeze(1).expand(1, steps, k, k),
        keys.MESSAGE: torch.zeros(1, steps, k, *net.inflow_shape),
    }, batch_size=[1, steps])


def test_information_travels_one_hop_per_step():
    net = _net()
    base = unroll(net, _chain_segment(net, 5))
    changed = unroll(net, _chain_segment(net, 5, perturb=3.0))
    reached = (changed - base).abs().amax(-1)[0] > 0  # [steps, K]
    for t in range(5):
        hops = [4 - j for j in range(5)]  # chain distance from the perturbed agent
        assert all(h <= t for h, r in zip(hops, reached[t].tolist()) if r), t  # never faster
        assert reached[t, 4 - t], t  # and the frontier advances one hop per step


@pytest.mark.parametrize(("comm_size", "expect_gradient"), [(N, True), (0, False)])
def test_loss_at_t_reaches_step_t_minus_2_only_through_messages(comm_size, expect_gradient):
    net = _net(comm_size=comm_size)
    segment = _chain_segment(net, 4)
    logits = unroll(net, segment)
    logits[0, 3, 0].sum().backward()  # agent 0 at step 3
    grad = segment[keys.OBSERVATION].grad[0]  # [steps, K, P]
    assert grad[1].abs().sum() > 0 if expect_gradient else grad[1].abs().sum() == 0  # step t-2
    assert grad[0, 3].abs().sum() > 0 if expect_gradient else grad[:3].abs().sum() == 0
    assert grad[3, 1:].abs().sum() == 0  # the other agents' current observations do not reach it


def test_learned_policy_acts_on_a_plain_env_of_any_size():
    for cls, obs_dim, k in ((RendezvousEnv, P, 7), (ParticleAssignmentEnv, 3 * P, 4)):
        net = _net(obs_dim=obs_dim)
        env = cls(num_agents=k, batch_size=[2], seed=0, horizon=5)
        episodes = run_episodes(env, make_actor(net))
        assert episodes.times.shape == (2,)


def test_invalid_network_arguments_name_the_field():
    with pytest.raises(ValueError, match="aggregate"):
        _net(aggregate="max")
    with pytest.raises(ValueError, match="input_norm"):
        _net(input_norm="z")
    with pytest.raises(ValueError, match="obs_dim"):
        _net(obs_dim=10)


def test_block_scales_feed_counts_normalised_and_values_scaled():
    from swarm_rl.modules.policy import DistributedPolicyNet

    net = DistributedPolicyNet(obs_dim=27, num_bins=9, comm_size=2, block_scales=[None, 0.0625, 1.0])
    counts, ranges, previous = torch.arange(9.0), 16 * torch.rand(9), torch.eye(9)[3]
    features = net.features(torch.cat([counts, ranges, previous]))
    plain = DistributedPolicyNet(obs_dim=9, num_bins=9, comm_size=2)
    assert torch.equal(features[:18], plain.features(counts))
    assert torch.equal(features[18:27], ranges * 0.0625) and torch.equal(features[27:], previous)
    assert net.mlp[0].in_features == 36 + 2  # the features and the summed inflow
    assert DistributedPolicyNet(**net.config()).config() == net.config()
    assert "block_scales" not in plain.config()  # a network of counts keeps its old config


@pytest.mark.parametrize("scales", [[None], [None, 0.0], [None, True], [None, "x"]])
def test_bad_block_scales_are_refused(scales):
    from swarm_rl.modules.policy import DistributedPolicyNet

    with pytest.raises(ValueError, match="block_scales must give None or a positive factor for each of the 2"):
        DistributedPolicyNet(obs_dim=18, num_bins=9, comm_size=2, block_scales=scales)
