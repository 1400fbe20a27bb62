import pytest
import torch
from torchrl.collectors import Collector
from torchrl.envs import Compose, InitTracker, TransformedEnv

from swarm_rl import keys
from swarm_rl.cli import main as cli
from swarm_rl.tasks import RendezvousEnv
from swarm_rl.evaluation.policies import load_learned_policy
from swarm_rl.modules.critic import CentralizedCritic, make_critic
from swarm_rl.modules.policy import DistributedPolicyNet, make_actor, make_primer
from swarm_rl.objectives.ppo import FinetuneLoss, reference_kl
from swarm_rl.io import checkpoint as ckpt
from swarm_rl.trainers import dagger, finetune_ppo
from swarm_rl.trainers.config import load_config
from swarm_rl.trainers.dagger import to_segments
from swarm_rl.trainers.initial import adopt_init

SIZES = ["env.num_agents=3", "env.num_envs=4", "collector.steps_per_batch=12", "loss.segment_length=3",
         "buffer.updates=4", "model.hidden=[16,16]", "comm_size=4", "eval.interval=0", "eval.final_agents=[3]",
         "eval.final_trials=2", "logger.backend=none", "collector.workers=1", "eval.workers=1"]
TINY = [*SIZES, "stage=finetune", "ppo.critic_hidden=[16]", "ppo.minibatch_size=5", "ppo.epochs=2",
        "ppo.critic_warmup=0", "train.lr=1e-2", "eval.baselines=[]"]


@pytest.fixture(scope="module")
def imitation_policy(tmp_path_factory):
    out = tmp_path_factory.mktemp("imitation")
    dagger.train(load_config([*SIZES, "train.iterations=2", "eval.baselines=[centralized]", "collector.prefetch=false",
                              "env.params={horizon: 40}",
                              "curriculum=[]", f"logger.out_dir={out}"]), progress=False)
    return out / "policy.pt"


def _config(out, *extra):
    return load_config([*TINY, f"logger.out_dir={out}", *extra])


def _parameters(net):
    return [p.detach().clone() for p in net.parameters()]


def test_one_ppo_iteration_changes_every_layer(tmp_path):
    cfg = _config(tmp_path, "init=none", "train.iterations=1")
    torch.manual_seed(cfg.seed)
    start, _ = finetune_ppo.build_networks(cfg, RendezvousEnv(num_agents=3, seed=0))
    result = finetune_ppo.train(cfg, progress=False)
    after = _parameters(result["net"])
    assert all(not torch.equal(a, b) for a, b in zip(_parameters(start), after, strict=True))
    assert len(result["history"]) == 1 and result["history"][0]["train/critic_only"] == 0.0


@pytest.mark.slow
def test_finetuning_starts_from_exactly_the_checkpoints_outputs(tmp_path, imitation_policy):
    cfg = _config(tmp_path, f"init={imitation_policy}", "model.hidden=[8]", "comm_size=2")
    env = RendezvousEnv(num_agents=6, batch_size=[2], seed=1, observe=["agent_ranges", "previous_action"])
    cfg = adopt_init(cfg)
    net, reference = finetune_ppo.build_networks(cfg, env)
    assert cfg.comm_size == 4 and list(cfg.model.hidden) == [16, 16]  # the checkpoint's architecture
    td = env.reset()
    loaded = load_learned_policy(imitation_policy, env)(td.clone())[keys.LOGITS]
    for candidate in (net, reference):
        logits = candidate.step(td[keys.OBSERVATION], torch.zeros(2, 6, *candidate.inflow_shape),
                                td[keys.NEIGHBOUR_BINS])[0]
        assert torch.equal(logits, loaded)


def test_critic_warmup_keeps_the_policy_and_the_unroll_reproduces_the_collected_log_probs(tmp_path, imitation_policy):
    result = finetune_ppo.train(_config(tmp_path, f"init={imitation_policy}", "train.iterations=2",
                                        "ppo.critic_warmup=2", "ppo.kl_coef=0.5"), progress=False)
    original = ckpt.build_net(ckpt.load(imitation_policy))
    for a, b in zip(original.state_dict().values(), result["net"].state_dict().values(), strict=True):
        assert torch.equal(a, b)
    for metrics in result["history"]:  # same parameters: recomputed = recorded log-probabilities
        assert abs(metrics["train/kl_approx"]) < 1e-6 and metrics["train/loss_kl"] < 1e-9
        assert metrics["train/clip_fraction"] == 0.0


@pytest.mark.slow
def test_finetune_resume_after_kill_matches_an_uninterrupted_run(tmp_path, imitation_policy, train_until_killed):
    iterations = 10
    extra = [f"init={imitation_policy}", f"train.iterations={iterations}", "ppo.kl_coef=0.1", "ppo.critic_warmup=2"]
    straight = finetune_ppo.train(_config(tmp_path / "straight", *extra), progress=False)["net"]

    killed = tmp_path / "killed"
    args = [*TINY, f"logger.out_dir={killed}", *extra, "logger.checkpoint_interval=1"]
    stopped_at = train_until_killed(args, killed, iterations=iterations)

    resumed = finetune_ppo.train(load_config(args), resume=True, progress=False)
    assert len(resumed["history"]) == iterations - stopped_at
    for a, b in zip(straight.state_dict().values(), resumed["net"].state_dict().values(), strict=True):
        assert torch.equal(a, b)


def test_finetuned_policy_loads_in_evaluate(tmp_path, imitation_policy, capsys):
    assert cli(["train", "--no-progress", *TINY, f"init={imitation_policy}", "train.iterations=1",
                f"logger.out_dir={tmp_path / 'run'}"]) == 0
    assert ckpt.load(tmp_path / "run" / "policy.pt")["config"]["stage"] == "finetune"
    code = cli(["evaluate", "--agents", "3", "--trials", "2", "--no-progress", "--out", str(tmp_path / "ev"),
                "--policies", str(tmp_path / "run" / "policy.pt")])
    assert code == 0
    assert "policy.pt | 3 | 2 |" in capsys.readouterr().out


@pytest.mark.parametrize(("override", "field"), [
    ("ppo.kl_coef=-0.1", "ppo.kl_coef"), ("stage=rl", "stage"), ("ppo.gamma=1.5", "ppo.gamma"),
    ("ppo.bogus=1", "ppo.bogus"),
])
def test_bad_finetune_config_is_a_clear_error(override, field, capsys):
    assert cli(["train", "stage=finetune", "init=none", override]) == 2
    assert field in capsys.readouterr().err


@pytest.mark.parametrize("stage", ["imitation", "finetune"])
def test_a_missing_init_checkpoint_is_a_one_line_error_naming_the_file(stage, tmp_path, capsys):
    missing = tmp_path / "nowhere.pt"
    assert cli(["train", f"stage={stage}", f"init={missing}", f"logger.out_dir={tmp_path / 'run'}"]) == 2
    err = capsys.readouterr().err.strip()
    assert str(missing) in err and len(err.splitlines()) == 1
    assert not (tmp_path / "run").exists()


def test_reference_kl_is_zero_for_the_same_policy_and_matches_the_formula():
    logits = torch.tensor([[0.0, 0.0], [1.0, -1.0]])
    assert reference_kl(logits, logits).item() == pytest.approx(0.0, abs=1e-7)
    p = torch.softmax(torch.tensor([1.0, -1.0]), -1)  # current policy of row 2; the reference is uniform
    expected = (0.5 * (0.5 / p).log()).sum().item() / 2  # KL(ref || p), averaged with row 1's 0
    assert reference_kl(logits, torch.zeros(2, 2)).item() == pytest.approx(expected)


def test_ppo_gradient_reaches_the_message_outflow_through_the_unroll():
    b, k, length = 3, 5, 4
    torch.manual_seed(0)
    base = RendezvousEnv(num_agents=k, batch_size=[b], seed=2, expert_labels=False, diameter_shaping=1.0)
    net = DistributedPolicyNet(obs_dim=base.observation_dim, num_bins=base.num_bins, comm_size=3, hidden=[16])
    env = TransformedEnv(base, Compose(InitTracker(), make_primer(net, k)))
    collector = Collector(env, make_actor(net, log_prob=True), frames_per_batch=b * length, total_frames=-1,
                          reset_at_each_iter=True, auto_register_policy_transforms=False)
    batch = next(iter(collector))
    collector.shutdown()
    critic = make_critic(CentralizedCritic(inputs={"positions": (k, 2), "velocities": (k, 2)}, hidden=[8]))
    loss_fn = FinetuneLoss(net=net, critic=critic, reference=None, clip_epsilon=0.2, entropy_coef=0.0,
                           critic_coef=1.0, kl_coef=0.0, gamma=0.99, lmbda=0.95)
    loss_fn.advantages(batch)
    segments = to_segments(batch, length, finetune_ppo.PPO_KEYS).reshape(-1, length)  # [B, l]
    loss_fn(segments)["loss_objective"].backward()
    last = net.mlp[-1].weight.grad  # rows P onward produce the outflow: they reach the loss only via messages
    assert last[: base.num_bins].abs().sum() > 0 and last[base.num_bins :].abs().sum() > 0


@pytest.mark.parametrize("task", ["rendezvous", "particle_assignment", "guided_navigation"])
def test_each_shipped_finetune_config_starts_from_a_shipped_checkpoint_of_its_task(task, monkeypatch):
    from pathlib import Path

    monkeypatch.chdir(Path(__file__).resolve().parents[1])  # the config's init is relative to the repository
    cfg = load_config([f"task={task}", "stage=finetune"])
    state = ckpt.load(cfg.init)
    assert state["task"] == task
