"""The imitation loss: the unrolled cross-entropy to the expert, optionally with "hold" weighted
and a term that keeps the visibility links."""

import pytest
import torch
import torch.nn.functional as F
from tensordict import TensorDict

from swarm_rl import keys
from swarm_rl.cli import main as cli
from swarm_rl.modules.policy import DistributedPolicyNet
from swarm_rl.modules.unroll import unroll
from swarm_rl.objectives import ImitationLoss
from swarm_rl.objectives.imitation import link_keeping_term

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


def _ambiguous(*, hold: slice, move: slice, action: int):
    """A net and segments in which every swarm sees the same, some labelled hold and the
    others ``action``."""
    net = _net()
    segments = _segments(net)
    labels = segments.get(keys.EXPERT_ACTION)
    labels[hold] = 0
    labels[move] = action
    segments.get(keys.OBSERVATION)[:] = 1.0
    segments.get(keys.NEIGHBOUR_BINS)[:] = segments.get(keys.NEIGHBOUR_BINS)[0].clone()
    return net, segments


def _fit(net, segments, loss, *, steps: int) -> None:
    optimizer = torch.optim.Adam(net.parameters(), lr=1e-2)
    for _ in range(steps):
        optimizer.zero_grad()
        loss(segments)["loss_imitation"].backward()
        optimizer.step()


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
        net, segments = _ambiguous(hold=slice(N // 2, None), move=slice(None, N // 2), action=3)
        _fit(net, segments, ImitationLoss(net, hold_weight=weight), steps=500)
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


def _allowed(segments, seed=2):
    g = torch.Generator().manual_seed(seed)
    allowed = torch.rand(*segments.get(keys.EXPERT_ACTION).shape, P, generator=g) < 0.5
    allowed[..., 0] = True  # "hold", as the shield always allows it
    return allowed


def test_the_link_keeping_term_is_minus_the_log_probability_of_the_allowed_actions():
    logits = torch.tensor([[0.0, 1.0, 2.0], [3.0, 0.0, -1.0], [1.0, 1.0, 1.0]], requires_grad=True)
    allowed = torch.tensor([[True, False, True], [False, True, True], [False, False, False]])
    p = logits.softmax(-1)
    expected = -(torch.log(p[0, 0] + p[0, 2]) + torch.log(p[1, 1] + p[1, 2])) / 2  # the third row allows none
    term = link_keeping_term(logits, allowed)
    torch.testing.assert_close(term, expected)
    term.backward()
    assert (logits.grad[:2][~allowed[:2]] > 0).all() and (logits.grad[:2][allowed[:2]] < 0).all()
    assert torch.equal(logits.grad[2], torch.zeros(3))


def test_keep_links_adds_its_term_and_reports_the_unsafe_choices():
    net = _net()
    segments = _segments(net)
    allowed = _allowed(segments)
    logits = unroll(net, segments)
    plain = ImitationLoss(net)(segments)
    segments.set(keys.ALLOWED_ACTIONS, allowed)
    out = ImitationLoss(net, keep_links=0.5)(segments)
    torch.testing.assert_close(out["loss_imitation"], plain["loss_imitation"] + 0.5 * link_keeping_term(logits, allowed))
    unsafe = (~allowed.gather(-1, logits.argmax(-1, keepdim=True))).float().mean()
    torch.testing.assert_close(out["unsafe"], unsafe)
    assert 0 < unsafe < 1 and "unsafe" not in plain.keys()
    assert keys.ALLOWED_ACTIONS in ImitationLoss(net, keep_links=0.5).in_keys
    with pytest.raises(KeyError, match="shield_labels"):
        ImitationLoss(net, keep_links=1.0)(segments.exclude(keys.ALLOWED_ACTIONS))
    with pytest.raises(ValueError, match="keep_links"):
        ImitationLoss(net, keep_links=-1.0)


def test_fitting_with_keep_links_leaves_no_most_likely_action_that_breaks_a_link():
    # labels that disagree with the allowed sets: the cross-entropy alone keeps unsafe choices
    unsafe = {}
    for weight in (0.0, 2.0):
        net, segments = _ambiguous(hold=slice(None, N // 2), move=slice(N // 2, None), action=5)
        allowed = _allowed(segments)
        allowed[..., 5] = False  # the move breaks a link
        segments.set(keys.ALLOWED_ACTIONS, allowed)
        _fit(net, segments, ImitationLoss(net, keep_links=weight), steps=300)
        choice = unroll(net, segments).argmax(-1)
        unsafe[weight] = (~allowed.gather(-1, choice.unsqueeze(-1))).float().mean().item()
    assert unsafe[2.0] == 0.0 < unsafe[0.0]


@pytest.mark.parametrize(("override", "named"), [
    ("loss.keep_links=-1", "loss.keep_links must be a finite number >= 0"),
    ("loss.keep_links=1", "loss.keep_links > 0 needs env.shield_labels=true"),
])
def test_a_bad_keep_links_is_a_one_line_error(override, named, tmp_path, capsys):
    assert cli(["train", "env.shield_labels=false", override, f"logger.out_dir={tmp_path}"]) == 2
    err = capsys.readouterr().err
    assert named in err and err.count("\n") == 1


def test_a_run_with_keep_links_learns_from_the_allowed_actions_in_its_buffer(tmp_path):
    from swarm_rl.io import checkpoint as ckpt
    from swarm_rl.trainers.config import load_config
    from swarm_rl.trainers.dagger import train
    from swarm_rl.trainers.replay import PackedReplayBuffer

    tiny = ["env.num_agents=4", "env.num_envs=3", "collector.prefetch=false", "collector.steps_per_batch=6",
            "loss.segment_length=3", "buffer.updates=4", "model.hidden=[8]", "comm_size=4", "train.iterations=2",
            "eval.interval=0", "eval.final_agents=[4]", "eval.final_trials=1", "eval.baselines=[]",
            "logger.backend=none", "curriculum=[]", "env.shield_labels=true", "buffer.capacity=40",
            "buffer.batch_size=4"]
    runs = {w: train(load_config([*tiny, f"loss.keep_links={w}", f"logger.out_dir={tmp_path / str(w)}"]),
                     progress=False) for w in (0, 1)}
    assert all("train/unsafe" in m for m in runs[1]["history"]) and "train/unsafe" not in runs[0]["history"][0]
    assert runs[0]["history"][0]["train/loss"] != runs[1]["history"][0]["train/loss"]  # the same first batch
    buffer = PackedReplayBuffer(capacity=40, batch_size=4, num_agents=4, num_bins=9)
    buffer.load_state_dict(ckpt.load(tmp_path / "1" / "checkpoint.pt")["buffer"])
    assert buffer.sample().get(keys.ALLOWED_ACTIONS).dtype == torch.bool
