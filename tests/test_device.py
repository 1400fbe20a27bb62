"""Every tensor follows ``device=``: the env, routing, policy, DAgger, PPO and evaluate on a device.

The ``device`` fixture runs each test twice: ``cpu-strict`` passes ``device="cpu"`` explicitly
inside :func:`swarm_rl.devices.strict_device`, where any tensor that swarm-rl code creates
without ``device=`` is a ``meta`` tensor that fails at its first use (so a forgotten
``device=`` fails here, on a machine without a GPU); ``cuda`` runs on the GPU and is
skipped where none is available. ``pytest -m device`` runs only these tests.
"""

import os

import pytest
import torch
from tensordict import TensorDictBase
from torchrl.envs import Compose, InitTracker, TransformedEnv

from swarm_rl import keys
from swarm_rl.cli import main as cli
from swarm_rl.devices import PACKAGE_DIR, check_device, strict_device
from swarm_rl.tasks import RendezvousEnv
from swarm_rl.tasks import make_env, task_names
from swarm_rl.core.geometry import visible_bins
from swarm_rl.evaluation import evaluate
from swarm_rl.modules import MessageChannel, route, unroll
from swarm_rl.modules.policy import DistributedPolicyNet, make_actor, make_primer
from swarm_rl.io import checkpoint as ckpt
from swarm_rl.trainers import dagger, finetune_ppo
from swarm_rl.trainers.config import load_config
from swarm_rl.transforms import ExpertLabels, Faults, NeighbourGraph

pytestmark = pytest.mark.device
TASKS = task_names()  # every registered task
TINY = ["env.num_agents=4", "env.num_envs=3",
        "collector.prefetch=false", "env.params={horizon: 40}", "collector.steps_per_batch=6",
        "loss.segment_length=3", "buffer.updates=4",
        "model.hidden=[16]", "comm_size=3", "eval.interval=0", "eval.final_agents=[4]", "eval.final_trials=2",
        "eval.baselines=[centralized]", "logger.backend=none"]


@pytest.fixture(params=["cpu-strict", "cuda"])
def device(request):
    if request.param == "cuda":
        if not torch.cuda.is_available():
            pytest.skip("no CUDA device")
        yield torch.device("cuda")
    else:
        with strict_device():
            yield torch.device("cpu")


def _assert_on(td: TensorDictBase, device: torch.device) -> None:
    for key, value in td.items(True, True):
        assert value.device.type == device.type, f"{key} is on {value.device}, not {device}"


def _assert_specs_on(env, device: torch.device) -> None:
    for spec in (env.full_observation_spec, env.full_action_spec, env.full_reward_spec, env.full_done_spec,
                 env.full_state_spec):
        for key, leaf in spec.items(True, True):
            assert leaf.device.type == device.type, f"spec of {key} is on {leaf.device}, not {device}"


def test_env_with_expert_labels_reaches_its_goal_on_the_device(device):
    for task in TASKS:
        env = make_env(task, num_agents=5, batch_size=[3], seed=0, device=device)
        td = env.reset()
        td_start = td.clone()
        _assert_on(td, device)
        _assert_specs_on(env, device)
        assert env.action_centres.device.type == device.type
        reached = torch.zeros(3, dtype=torch.bool, device=device)
        for _ in range(env.horizon):  # the collector's loop: a swarm at its goal starts anew
            td.set(keys.ACTION, td.get(keys.EXPERT_ACTION))
            out, td = env.step_and_maybe_reset(td)
            _assert_on(out, device)
            assert torch.isfinite(out.get(("next", *keys.POSITIONS))).all()
            reached |= out.get(("next", keys.TERMINATED)).reshape(-1)
            if reached.all():
                break
        assert reached.all(), f"{task}: the expert did not reach the goal in every swarm"
        on_cpu = make_env(task, num_agents=5, batch_size=[3], seed=0, device="cpu").reset()
        for key in (keys.POSITIONS, keys.OBSERVATION, keys.EXPERT_ACTION):  # a seed's starts on every device
            assert torch.equal(td_start.get(key).cpu(), on_cpu.get(key)), key


def test_route_and_channel_on_the_device_match_the_cpu(device):
    gen = torch.Generator(device="cpu").manual_seed(3)
    positions = 1.5 * torch.rand(3, 5, 2, generator=gen, device="cpu")
    bins = visible_bins(positions, d_lim=1.0, r_in=0.2, num_sectors=8).bins
    message_out = torch.randn(3, 5, 9, 4, generator=gen, device="cpu")
    for reduce in ("mean", "sum"):
        on_device = route(message_out.to(device), bins.to(device), reduce=reduce, self_messages=True)
        assert on_device.device.type == device.type
        torch.testing.assert_close(on_device.cpu(), route(message_out, bins, reduce=reduce, self_messages=True))
    silent = torch.tensor([[True, False, False, False, False]] * 3, device="cpu")
    faulty = [MessageChannel(dropout=0.3, noise=0.1, seed=5) for _ in range(2)]  # same draws on both
    got = faulty[0](message_out.to(device), bins.to(device), reduce="mean", self_messages=False,
                    silent=silent.to(device))
    torch.testing.assert_close(got.cpu(), faulty[1](message_out, bins, reduce="mean", self_messages=False,
                                                    silent=silent))


def test_policy_forward_and_unroll_on_the_device_match_the_cpu(device):
    env = make_env("rendezvous", num_agents=5, batch_size=[3], seed=1, device=device)
    torch.manual_seed(0)
    cpu_net = DistributedPolicyNet(obs_dim=env.observation_dim, num_bins=env.num_bins, comm_size=4,
                                   aggregate="concat", hidden=(8,))
    net = DistributedPolicyNet(**cpu_net.config()).to(device)
    net.load_state_dict(cpu_net.state_dict())
    tenv = TransformedEnv(env, Compose(InitTracker(), make_primer(net, 5, device=device)))
    rollout = tenv.rollout(4, make_actor(net), break_when_any_done=False)
    _assert_on(rollout, device)
    _assert_specs_on(tenv, device)  # the message primer's too
    segment = rollout.select(keys.OBSERVATION, keys.NEIGHBOUR_BINS, keys.MESSAGE, keys.IS_INIT)
    logits = unroll(net, segment)  # [3, 4, 5, 9]
    assert logits.device.type == device.type and logits.shape == (3, 4, 5, 9)
    torch.testing.assert_close(logits, rollout.get(keys.LOGITS))  # the unroll recomputes the acting logits
    torch.testing.assert_close(logits.cpu(), unroll(cpu_net, segment.cpu()))
    logits.logsumexp(-1).mean().backward()
    assert all(p.grad is not None and p.grad.device.type == device.type for p in net.parameters())


def test_transforms_on_the_device_reproduce_the_envs_output(device):
    for task in TASKS:
        env = make_env(task, num_agents=5, batch_size=[2], seed=2, device=device)
        td = env.reset()
        out = NeighbourGraph()._call(td.clone()) if task == "rendezvous" else td.clone()
        out = ExpertLabels(task=task)._call(out)
        for key in (keys.EXPERT_ACTION, keys.OBSERVATION, keys.NEIGHBOUR_BINS):
            assert torch.equal(out.get(key), td.get(key)), key


@pytest.mark.slow
def test_dagger_then_ppo_train_on_the_device(device, tmp_path):
    common = [*TINY, f"device={device.type}", "train.iterations=3"]
    imitation = dagger.train(load_config([*common, "buffer.capacity=12", "buffer.batch_size=2",
                                          "collector.beta=0.5", f"logger.out_dir={tmp_path / 'il'}"]),
                             progress=False)
    assert len(imitation["history"]) == 3 and all(torch.isfinite(torch.tensor(m["train/loss"]))
                                                   for m in imitation["history"])
    assert next(imitation["net"].parameters()).device.type == device.type
    policy = ckpt.load(tmp_path / "il" / "policy.pt")
    assert all(v.device.type == "cpu" for v in policy["state_dict"].values())  # a file for any device
    finetuned = finetune_ppo.train(load_config([*common, "stage=finetune", f"init={tmp_path / 'il' / 'policy.pt'}",
                                                "train.iterations=1", "ppo.kl_coef=0.1", "ppo.epochs=1",
                                                "ppo.minibatch_size=2", "ppo.critic_hidden=[8]", "ppo.critic_warmup=0",
                                                f"logger.out_dir={tmp_path / 'ppo'}"]), progress=False)
    metrics = finetuned["history"][0]
    assert torch.isfinite(torch.tensor([metrics["train/loss_objective"], metrics["train/loss_kl"]])).all()
    assert metrics["train/loss_kl"] > 0  # the reference (imitation) network ran on the device too
    assert next(finetuned["net"].parameters()).device.type == device.type
    resumed = dagger.train(load_config([*common, "buffer.capacity=12", "buffer.batch_size=2", "collector.beta=0.5",
                                        "train.iterations=4", f"logger.out_dir={tmp_path / 'il'}"]),
                           resume=True, progress=False)
    assert len(resumed["history"]) == 1  # the checkpoint (optimizer, buffer, RNG) loads back onto the device


@pytest.mark.slow
def test_evaluate_on_the_device(device, tmp_path):
    net = DistributedPolicyNet(obs_dim=9, num_bins=9, comm_size=3, hidden=(8,))
    payload = ckpt.policy_payload(task="rendezvous", net=net, env_params={}, config=None)
    ckpt.save_atomic(payload, tmp_path / "policy.pt")
    policies = ["centralized", "circumcenter", str(tmp_path / "policy.pt")]
    rows = evaluate(task="rendezvous", policies=policies, agents=[4], trials=3, seed=7, hold_steps=5,
                    device=device, progress=False)
    assert [r["policy"] for r in rows] == policies and rows[0]["convergence_rate"] == 100.0
    faults = Faults(message_dropout=0.2, agent_failure=0.25, failure_step=2, observation_noise=0.05)
    rows = evaluate(task="rendezvous", policies=policies, agents=[4], trials=3, seed=7, faults=faults,
                    device=device, progress=False)
    assert rows[0]["convergence_rate"] == 100.0 and all(r["trials"] == 3 for r in rows)
    rows = evaluate(task="particle_assignment", policies=["centralized"], agents=[3], trials=2, seed=7,
                    device=device, progress=False)
    assert rows[0]["convergence_rate"] == 100.0


# ----- the strict mode itself, and the device names ----------------------------------
def _planted(source: str):
    """A function compiled as if it were a file of the package (strict_device watches those)."""
    namespace = {"torch": torch}
    exec(compile(source, f"{PACKAGE_DIR}/planted_bug.py", "exec"), namespace)  # noqa: S102 - test code
    return namespace["planted"]


def test_strict_device_catches_a_planted_device_less_tensor(monkeypatch):
    if os.environ.get("SWARM_RL_STRICT_DEVICE") == "1":
        pytest.skip("compares with the code outside strict_device, which conftest's strict mode wraps")
    planted = _planted("def planted(x):\n    return x + torch.zeros(x.shape)\n")
    x = torch.ones(3, device="cpu")
    assert torch.equal(planted(x), x)  # on the CPU the bug is invisible
    with strict_device(), pytest.raises(RuntimeError, match=r"without device= at swarm_rl/planted_bug\.py:2"):
        planted(x)
    with strict_device():  # an explicit device, and tensors made by torch itself, are left alone
        assert torch.zeros(2, device="cpu").device.type == "cpu" and torch.zeros(2).device.type == "cpu"

    expert = RendezvousEnv._expert
    labels = _planted("def planted(expert, k):\n    return lambda *a, **kw: expert(*a, **kw) + torch.zeros(k).long()\n")
    monkeypatch.setattr(RendezvousEnv, "_expert", labels(expert, 4))
    env = RendezvousEnv(num_agents=4, batch_size=[2], seed=0, device="cpu")
    env.reset()  # runs on the CPU...
    with strict_device(), pytest.raises(RuntimeError, match="planted_bug.py:2 reached"):
        env.reset()  # ...and the strict mode names the line


def test_a_device_this_machine_lacks_is_a_one_line_error(capsys):
    assert check_device("cpu") == torch.device("cpu")
    with pytest.raises(ValueError, match="device must name a torch device"):
        check_device("gpu")
    with pytest.raises(ValueError, match="config field device must be cpu, cuda"):
        load_config(["device=meta"])
    with pytest.raises(ValueError, match="env.params must not set device"):
        load_config(["env.params={device: cpu}"])
    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    with pytest.raises(ValueError, match="config field device is 'cuda' but CUDA is not available"):
        load_config(["device=cuda"])
    assert cli(["evaluate", "--device", "cuda", "--agents", "4", "--trials", "1", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("swarm-rl: error: --device is 'cuda' but CUDA is not available") and "\n" not in err
