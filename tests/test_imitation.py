"""The imitation loss: the unrolled cross-entropy to the expert, optionally with "hold" weighted."""

import pytest
import torch
import torch.nn.functional as F
from tensordict import TensorDict

from swarm_rl import keys
from swarm_rl.cli import main as cli
from swarm_rl.modules.policy import DistributedPolicyNet
from swarm_rl.modules.unroll import unroll
from swarm_rl.objectives import ImitationLoss

N, L, K, P, C = 4, 3, 5, 9, 6  # segments, steps, agents, bins, message size


def _net():
    torch.manual_seed(0)
    return DistributedPolicyNet(obs_dim=P, num_bins=P, comm_size=C, aggregate="concat", hidden=[16])


def _segments(net):
    g = torch.Generator().manual_seed(1)
    labels = torch.randint(0, P, (N, L, K), generator=g)
    labels[:, :, :2] = 0  # plenty of "hold" labels
    return TensorDict({
        keys.OBSERVATION: torch.randint(0, K, (N, L, K, P), generator=g).float(),
        keys.NEIGHBOUR_BINS: torch.randint(0, P + 1, (N, L, K, K), generator=g),
        keys.EXPERT_ACTION: labels,
        keys.IS_INIT: torch.zeros(N, L, 1, dtype=torch.bool),
        keys.MESSAGE: torch.zeros(N, L, K, *net.inflow_shape),
    }, batch_size=[N, L])


def test_the_loss_is_the_mean_cross_entropy_and_hold_weight_reweights_the_hold_labels():
    net = _net()
    segments = _segments(net)
    logits = unroll(net, segments).flatten(0, -2)
    labels = segments.get(keys.EXPERT_ACTION).flatten()
    terms = F.cross_entropy(logits, labels, reduction="none")
    plain = ImitationLoss(net)(segments)["loss_imitation"]
    torch.testing.assert_close(plain, terms.mean())
    w = torch.where(labels == 0, 0.25, 1.0)
    weighted = ImitationLoss(net, hold_weight=0.25)(segments)["loss_imitation"]
    torch.testing.assert_close(weighted, (w * terms).sum() / w.sum())
    assert not torch.allclose(weighted, plain)


def test_a_hold_weight_below_one_moves_probability_away_from_hold():
    # the same ambiguous sample labelled hold and move equally often: the fit puts less on hold
    fits = {}
    for weight in (1.0, 0.5):
        net = _net()
        segments = _segments(net)
        labels = segments.get(keys.EXPERT_ACTION)
        labels[:] = 0
        labels[: N // 2] = 3
        segments.get(keys.OBSERVATION)[:] = 1.0  # every swarm sees the same, its labels differ
        segments.get(keys.NEIGHBOUR_BINS)[:] = segments.get(keys.NEIGHBOUR_BINS)[0].clone()
        loss = ImitationLoss(net, hold_weight=weight)
        optimizer = torch.optim.Adam(net.parameters(), lr=1e-2)
        for _ in range(500):
            optimizer.zero_grad()
            loss(segments)["loss_imitation"].backward()
            optimizer.step()
        fits[weight] = unroll(net, segments).softmax(-1)[..., 0].mean().item()
    assert fits[1.0] == pytest.approx(0.5, abs=0.05)
    assert fits[0.5] == pytest.approx(1 / 3, abs=0.05)  # the weighted optimum: 0.5 * 0.5 / (0.5 * 0.5 + 0.5)


@pytest.mark.parametrize("value", ["0", "-1", "inf"])
def test_a_hold_weight_that_is_not_a_positive_number_is_a_one_line_error(value, tmp_path, capsys):
    tiny = ["env.num_agents=3", "env.num_envs=2",
            "collector.prefetch=false", "collector.steps_per_batch=6", "model.hidden=[8]",
            "train.iterations=1", "eval.interval=0", "eval.final_trials=1", f"logger.out_dir={tmp_path}"]
    assert cli(["train", *tiny, f"loss.hold_weight={value}"]) == 2
    err = capsys.readouterr().err
    assert "loss.hold_weight" in err and err.count("\n") == 1
    with pytest.raises(ValueError, match="hold_weight"):
        ImitationLoss(_net(), hold_weight=float(value))
