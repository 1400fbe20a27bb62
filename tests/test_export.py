import functools
import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from swarm_rl import keys
from swarm_rl.cli import main
from swarm_rl.core import geometry
from swarm_rl.tasks import make_env
from swarm_rl.deploy import AgentShield
from swarm_rl.export import FORMAT, export_agent, metadata_path, shield_path
from swarm_rl.modules.policy import DistributedPolicyNet, make_actor
from swarm_rl.io.checkpoint import build_net, load, observed_blocks, policy_payload, save_atomic
from examples_loader import load_example  # tests/examples_loader.py

ROOT = Path(__file__).resolve().parents[1]
CHECKPOINTS = ["rendezvous_n25", "rendezvous_n0", "particle_assignment_n25", "guided_navigation_n25"]
SUFFIX = {"export": ".pt2", "torchscript": ".pt", "onnx": ".onnx"}
NUM_INPUTS = 1000


def _example():
    return load_example("onboard_agent")


onboard = _example()


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """Each shipped checkpoint exported once per format: {(name, format): program path}."""
    folder = tmp_path_factory.mktemp("agents")
    cache = {}

    def get(name: str, format: str) -> Path:
        if (name, format) not in cache:
            cache[name, format] = export_agent(ROOT / "checkpoints" / f"{name}.pt",
                                               folder / f"{name}{SUFFIX[format]}")[0]
        return cache[name, format]

    return get


def _random_inputs(net: DistributedPolicyNet, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """[N, obs_dim] neighbour counts 0..6 and [N, *inflow_shape] inflows in the range of a
    real one (a mean of tanh outputs, or a sum of P of them)."""
    observation = torch.randint(0, 7, (NUM_INPUTS, net.obs_dim), generator=generator).float()
    scale = net.num_bins if net.aggregate == "sum" else 1.0
    inflow = scale * (2 * torch.rand(NUM_INPUTS, *net.inflow_shape, generator=generator) - 1)
    return observation, inflow


@functools.cache
@torch.no_grad()
def _inputs_and_module_outputs(name: str):
    """1,000 random inputs and, for each, the TorchRL actor's action probabilities (a swarm
    of one agent that sees nobody, so the logits are the network's) and the network's
    outflow. One input at a time, as on a robot: a batched matmul sums in another order
    (differences of a few 1e-6 in float32)."""
    net = build_net(load(ROOT / "checkpoints" / f"{name}.pt"))
    actor = make_actor(net)
    observation, inflow = _random_inputs(net, torch.Generator().manual_seed(7))
    probs, outflow = [], []
    for o, i in zip(observation, inflow):
        td = TensorDict({keys.OBSERVATION: o[None, None], keys.MESSAGE: i[None, None],
                         keys.NEIGHBOUR_BINS: torch.full((1, 1, 1), net.num_bins)}, batch_size=[1])
        probs.append(actor.get_dist(td).probs[0, 0])
        outflow.append(net(o, i)[1])
    return net, observation, inflow, torch.stack(probs), torch.stack(outflow)


@pytest.mark.parametrize("format", ["export", "torchscript"])
@pytest.mark.parametrize("name", CHECKPOINTS)
def test_exported_agent_reproduces_the_module_on_random_inputs(exported, name, format):
    program, _ = onboard.load_agent(exported(name, format))
    net, observation, inflow, probs, outflow = _inputs_and_module_outputs(name)
    with torch.no_grad():
        outputs = [program(o, i) for o, i in zip(observation, inflow)]
    assert outputs[0][0].shape == (net.num_bins,) and outputs[0][1].shape == (net.num_bins, net.comm_size)
    torch.testing.assert_close(torch.stack([p for p, _ in outputs]), probs, rtol=0, atol=1e-6)
    torch.testing.assert_close(torch.stack([f for _, f in outputs]), outflow, rtol=0, atol=1e-6)


def test_onnx_agent_reproduces_the_module_on_random_inputs(tmp_path):
    pytest.importorskip("onnx")
    from onnx.reference import ReferenceEvaluator

    name = "rendezvous_n25"
    program, _ = export_agent(ROOT / "checkpoints" / f"{name}.pt", tmp_path / "agent.onnx")
    session = ReferenceEvaluator(str(program))
    _, observation, inflow, probs, outflow = _inputs_and_module_outputs(name)
    outputs = [session.run(None, {"observation": o.numpy(), "inflow": i.numpy()}) for o, i in zip(observation, inflow)]
    torch.testing.assert_close(torch.from_numpy(np.stack([p for p, _ in outputs])), probs, rtol=0, atol=1e-6)
    # numpy's float32 matmul sums in another order than torch's: outflows agree to a few 1e-6
    torch.testing.assert_close(torch.from_numpy(np.stack([f for _, f in outputs])), outflow, rtol=0, atol=1e-5)


def test_onnx_export_without_onnx_names_the_missing_package(tmp_path, monkeypatch):
    find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "onnx" else find_spec(name, *a))
    with pytest.raises(ValueError, match="ONNX export needs the onnx package"):
        export_agent(ROOT / "checkpoints" / "rendezvous_n0.pt", tmp_path / "agent.onnx")


@pytest.mark.parametrize("name", CHECKPOINTS)
def test_metadata_describes_the_agent_and_its_task(exported, name):
    program = exported(name, "export")
    meta = json.loads(metadata_path(program).read_text())
    payload = load(ROOT / "checkpoints" / f"{name}.pt")
    env = make_env(payload["task"], num_agents=3, batch_size=[1], seed=0, expert_labels=False,
                   observe=observed_blocks(payload))
    assert meta["format"] == FORMAT and meta["program"] == {"file": program.name, "format": "export"}
    assert meta["task"] == payload["task"] and meta["eps"] == env.eps
    assert (meta["num_bins"], meta["comm_size"], meta["obs_dim"]) == (
        env.num_bins, payload["net"]["comm_size"], env.observation_dim)
    assert meta["inflow_shape"] == [env.num_bins, payload["net"]["comm_size"]]  # shipped: concat
    assert len(meta["observation_blocks"]) * meta["num_bins"] == meta["obs_dim"]
    assert (meta["d_lim"], meta["r_in"], meta["num_sectors"]) == (env.d_lim, env.r_in, env.num_sectors)
    assert torch.equal(torch.tensor(meta["action_centres"]), env.action_centres)


def test_cli_export_writes_the_program_and_its_metadata(tmp_path, capsys):
    out = tmp_path / "sub" / "agent.pt"
    assert main(["export", str(ROOT / "checkpoints" / "rendezvous_n0.pt"), "--out", str(out),
                 "--format", "torchscript"]) == 0
    assert out.is_file() and json.loads(metadata_path(out).read_text())["program"]["format"] == "torchscript"
    assert str(out) in capsys.readouterr().out


@pytest.mark.parametrize("make_file, args, message", [
    (None, ["--out", "a.pt2"], "does not exist"),
    (lambda p: p.write_text("{}"), ["--out", "a.pt2"], "is not a swarm-rl checkpoint"),
    (lambda p: torch.save([1, 2], p), ["--out", "a.pt2"], "is not a swarm-rl checkpoint"),
    (lambda p: torch.save({"format": "swarm-rl/1"}, p), ["--out", "a.pt2"], "holds no learned policy"),
    ("shipped", ["--out", "a.onnx2"], "--out must end in one of .pt2"),
    ("shipped", ["--out", "a.pt", "--format", "export"], "--out must end in .pt2 for format 'export'"),
])
def test_export_errors_name_the_problem(tmp_path, capsys, make_file, args, message):
    source = ROOT / "checkpoints" / "rendezvous_n0.pt" if make_file == "shipped" else tmp_path / "in.pt"
    if callable(make_file):
        make_file(source)
    args = [str(tmp_path / a) if "." in a else a for a in args]  # output paths in tmp_path
    assert main(["export", str(source), *args]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "a.pt2").exists()


def test_example_bins_equal_the_library_bins():
    g = torch.Generator().manual_seed(3)
    relative = torch.cat([4 * torch.rand(500, 2, generator=g) - 2, torch.zeros(1, 2),
                          torch.tensor([[-1.0, 0.0], [0.5, -0.0], [0.0, 0.1]])])
    for sectors in (1, 5, 8):
        assert torch.equal(onboard.radial_bins(relative, r_in=0.2, num_sectors=sectors),
                           geometry.radial_bins(relative, r_in=0.2, num_sectors=sectors))


@pytest.mark.parametrize("shield", [True, False])
@pytest.mark.parametrize("name", CHECKPOINTS)
def test_robot_loops_act_like_the_torchrl_actor(exported, name, shield):
    result = onboard.simulate(str(exported(name, "export")), agents=5, seed=2, shield=shield,
                              checkpoint=str(ROOT / "checkpoints" / f"{name}.pt"), max_steps=60)
    assert result["goal_step"] is not None  # the swarm reached its goal
    assert result["action_mismatch_steps"] == 0 and result["max_observation_error"] == 0.0
    assert result["max_inflow_error"] < 1e-5
    assert (result["max_abs_inflow"] > 0.1) == (name != "rendezvous_n0")  # messages did flow


@pytest.mark.parametrize("format", ["export", "torchscript"])
def test_exported_shield_reproduces_the_module_on_random_scenes(exported, format):
    """Random scenes of 0 to 12 neighbours, some near the visibility radius and moving."""
    program = exported("rendezvous_n25", format)
    meta = json.loads(metadata_path(program).read_text())
    assert meta["shield"]["file"] == shield_path(program).name and shield_path(program).is_file()
    robot_shield = onboard.load_shield(program, meta)
    module = AgentShield(torch.tensor(meta["action_centres"]), d_lim=meta["d_lim"], **meta["gains"])
    g = torch.Generator().manual_seed(5)
    changed = 0
    for trial in range(200):
        d = trial % 13
        angle = 2 * math.pi * torch.rand(d, generator=g)
        radius = 0.7 + 0.3 * torch.rand(d, generator=g)
        offsets = torch.stack([radius * angle.cos(), radius * angle.sin()], dim=-1)
        velocities = 0.8 * (2 * torch.rand(d, 2, generator=g) - 1)
        inputs = (torch.rand(9, generator=g), 0.8 * (2 * torch.rand(2, generator=g) - 1), offsets, velocities,
                  torch.rand(d, generator=g) < 0.9)
        expected = module(*inputs)
        assert torch.equal(robot_shield(*inputs), expected), trial
        changed += int(expected != inputs[0].argmax())
    assert changed > 10  # the scenes do make the shield act


def test_robot_loops_behind_the_shield_keep_a_line_connected_like_the_torchrl_shield(exported):
    result = onboard.simulate(str(exported("rendezvous_n25", "export")), agents=12, seed=3, start="line",
                              checkpoint=str(ROOT / "checkpoints" / "rendezvous_n25.pt"), max_steps=25)
    assert result["shield_changes"] > 0 and result["action_mismatch_steps"] == 0


def test_robot_loops_sum_their_inflow_and_hear_themselves_like_the_actor(tmp_path):
    """The summed-inflow and self-message rules, on an untrained network."""
    torch.manual_seed(0)
    net = DistributedPolicyNet(obs_dim=9, num_bins=9, comm_size=4, aggregate="sum", self_messages=True)
    env_params = {"d_lim": 1.0, "r_in": 0.2, "num_sectors": 8}
    checkpoint = save_atomic(policy_payload(task="rendezvous", net=net, env_params=env_params, config=None),
                             tmp_path / "sum.pt")
    program, _ = export_agent(checkpoint, tmp_path / "sum.pt2")
    result = onboard.simulate(str(program), agents=5, seed=4, checkpoint=str(checkpoint), max_steps=12)
    assert result["steps"] >= 3 and result["action_mismatch_steps"] == 0
    assert result["max_abs_inflow"] > 0.1 and result["max_inflow_error"] < 1e-5


def test_example_demo_prints_one_cycle(exported, capsys):
    onboard.main([str(exported("particle_assignment_n25", "torchscript"))])
    out = capsys.readouterr().out
    assert "task particle_assignment" in out and "waypoint" in out and "robot 3 is beyond" in out


def _untrained_checkpoint(tmp_path, observe, task="rendezvous"):
    from swarm_rl.io.checkpoint import env_params

    env = make_env(task, num_agents=5, batch_size=[1], observe=observe)
    torch.manual_seed(1)
    net = DistributedPolicyNet(obs_dim=env.observation_dim, num_bins=9, comm_size=4, aggregate="concat",
                               block_scales=env.observation_scales)
    name = "_".join([task, *observe])
    return save_atomic(policy_payload(task=task, net=net, env_params=env_params(env), config=None),
                       tmp_path / f"{name}.pt")


def test_robot_loops_build_the_further_observation_blocks_like_the_env(tmp_path):
    checkpoint = _untrained_checkpoint(tmp_path, ["agent_ranges", "previous_action"])
    program, meta_path = export_agent(checkpoint, tmp_path / "blocks.pt2")
    meta = json.loads(meta_path.read_text())
    assert meta["observation_blocks"] == ["agents", "agent_ranges", "previous_action"]
    assert meta["observe"] == ["agent_ranges", "previous_action"]
    result = onboard.simulate(str(program), agents=8, seed=3, checkpoint=str(checkpoint), max_steps=25, start="line")
    assert result["steps"] >= 10 and result["action_mismatch_steps"] == 0
    assert result["max_observation_error"] == 0.0


def test_robot_loops_build_the_particle_assignment_blocks_like_the_env(tmp_path):
    observe = ["target_ranges", "kept_targets", "previous_action"]
    checkpoint = _untrained_checkpoint(tmp_path, observe, task="particle_assignment")
    program, meta_path = export_agent(checkpoint, tmp_path / "targets.pt2")
    meta = json.loads(meta_path.read_text())
    assert meta["observation_blocks"] == ["agents", "covered_targets", "uncovered_targets", *observe]
    result = onboard.simulate(str(program), agents=12, seed=5, checkpoint=str(checkpoint), max_steps=30,
                              shield=False)
    assert result["steps"] >= 10 and result["action_mismatch_steps"] == 0
    assert result["max_observation_error"] == 0.0


def test_evaluate_builds_the_env_a_checkpoint_observes_and_refuses_a_mix(tmp_path):
    from swarm_rl.evaluation import evaluate

    blocks = _untrained_checkpoint(tmp_path, ["agent_ranges"])
    plain = _untrained_checkpoint(tmp_path, [])
    rows = evaluate(task="rendezvous", policies=[str(blocks), f"shield:{blocks}", "centralized"], agents=[5],
                    trials=2, seed=0, env_kwargs={"horizon": 20}, workers=1)
    assert [row["policy"] for row in rows] == [str(blocks), f"shield:{blocks}", "centralized"]
    with pytest.raises(ValueError, match="the policies read different observations"):
        evaluate(task="rendezvous", policies=[str(blocks), str(plain)], agents=[5], trials=1, seed=0, workers=1)
    with pytest.raises(ValueError, match="the policies read different observations"):
        evaluate(task="rendezvous", policies=[str(blocks)], agents=[5], trials=1, seed=0, workers=1,
                 env_kwargs={"observe": "previous_action"})
