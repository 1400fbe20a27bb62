import math

import pytest
import torch

from swarm_rl import keys
from swarm_rl.cli import main as cli
from swarm_rl.tasks import ParticleAssignmentEnv, RendezvousEnv
from swarm_rl.evaluation.policies import load_learned_policy
from swarm_rl.io import checkpoint as ckpt
from swarm_rl.trainers import run as run_module
from swarm_rl.trainers.config import load_config, training_env_options
from swarm_rl.trainers.dagger import train
from swarm_rl.trainers.initial import adopt_init, initial_net

TINY = [
    "env.num_agents=3", "env.num_envs=4", "collector.steps_per_batch=12", "loss.segment_length=3", "buffer.updates=4",
    "model.hidden=[16,16]", "comm_size=4", "eval.interval=0", "eval.final_agents=[3]",
    "eval.final_trials=2", "eval.baselines=[centralized]", "logger.backend=none", "collector.workers=1",
    "collector.prefetch=false", "env.params={horizon: 40}", "eval.workers=1", "curriculum=[]",
]


def _config(tmp_path, *extra):
    return load_config([*TINY, f"logger.out_dir={tmp_path}", *extra])


def _assert_same_parameters(a, b):
    for x, y in zip(a.state_dict().values(), b.state_dict().values(), strict=True):
        assert torch.equal(x, y)


@pytest.mark.slow
def test_tiny_training_run_drives_the_loss_down(tmp_path):
    result = train(_config(tmp_path, "train.iterations=40", "train.lr=1e-2"), progress=False)
    losses = [m["train/loss"] for m in result["history"]]
    assert len(losses) == 40
    assert sum(losses[-5:]) / 5 < 0.7 * sum(losses[:5]) / 5
    assert (tmp_path / "checkpoint.pt").is_file() and (tmp_path / "policy.pt").is_file()
    assert (tmp_path / "eval" / "results.csv").is_file()


def test_aggregation_buffer_and_beta_mixture_run(tmp_path):
    cfg = _config(tmp_path, "train.iterations=3", "buffer.capacity=50", "buffer.batch_size=5",
                  "collector.beta=1.0", "collector.beta_decay=0.5")
    history = train(cfg, progress=False)["history"]
    assert [m["collect/beta"] for m in history] == [1.0, 0.5, 0.25]
    assert history[0]["collect/executed_expert_agreement"] == 1.0  # beta = 1: the expert drives


@pytest.mark.slow
def test_checkpoint_round_trip_and_mismatch_errors(tmp_path):
    net = train(_config(tmp_path, "train.iterations=2"), progress=False)["net"]
    blocks = ["agent_ranges", "previous_action"]  # the default config's
    with pytest.raises(ValueError, match=r"reads the observation blocks \['agent_ranges', 'previous_action'\]"):
        load_learned_policy(tmp_path / "policy.pt", RendezvousEnv(num_agents=6, seed=0))
    env = RendezvousEnv(num_agents=6, batch_size=[2], seed=0, observe=blocks)
    policy = load_learned_policy(tmp_path / "policy.pt", env)
    td = env.reset()
    logits_loaded = policy(td.clone())["agents", "logits"]
    logits_trained = net.eval().step(td["agents", "observation"], torch.zeros(2, 6, *net.inflow_shape),
                                     td["agents", "neighbour_bins"])[0]
    torch.testing.assert_close(logits_loaded, logits_trained)
    payload = ckpt.load(tmp_path / "policy.pt")
    assert payload["config"]["comm_size"] == 4 and "torch" in payload["versions"]
    with pytest.raises(ValueError, match="task"):
        load_learned_policy(tmp_path / "policy.pt", ParticleAssignmentEnv(num_agents=3, seed=0))
    with pytest.raises(ValueError, match="num_bins"):
        load_learned_policy(tmp_path / "policy.pt", RendezvousEnv(num_agents=3, num_sectors=6, seed=0, observe=blocks))
    with pytest.raises(ValueError, match="comm_size"):
        load_learned_policy(tmp_path / "policy.pt", env, comm_size=25)
    with pytest.raises(ValueError, match="not a swarm-rl checkpoint"):
        torch.save({"weights": 1}, tmp_path / "other.pt")
        load_learned_policy(tmp_path / "other.pt", env)


@pytest.mark.slow
@pytest.mark.parametrize("buffer", [[], ["buffer.capacity=20", "train.lr_schedule=cosine"]],
                         ids=["filling-buffer", "wrapping-buffer-cosine-lr"])
def test_resume_after_kill_matches_an_uninterrupted_run(tmp_path, train_until_killed, buffer):
    iterations = 14
    straight = train(_config(tmp_path / "straight", f"train.iterations={iterations}", *buffer), progress=False)["net"]

    killed = tmp_path / "killed"
    args = [*TINY, *buffer, f"logger.out_dir={killed}", f"train.iterations={iterations}",
            "logger.checkpoint_interval=1"]
    stopped_at = train_until_killed(args, killed, iterations=iterations)

    resumed = train(load_config(args), resume=True, progress=False)
    assert len(resumed["history"]) == iterations - stopped_at
    _assert_same_parameters(straight, resumed["net"])


@pytest.mark.slow
def test_resume_refuses_another_message_size(tmp_path):
    train(_config(tmp_path, "train.iterations=1"), progress=False)
    with pytest.raises(ValueError, match="comm_size"):
        train(_config(tmp_path, "train.iterations=2", "comm_size=2"), resume=True, progress=False)


@pytest.mark.parametrize(("override", "field"), [
    ("train.lr=abc", "train.lr"), ("bogus=1", "bogus"), ("model.aggregate=max", "model.aggregate"),
    ("collector.steps_per_batch=10", "collector.steps_per_batch"), ("task=flocking", "task"),
    ("env.patch_of=10", "env.patch_of"), ("env.patch_of=-1", "env.patch_of"),
])
def test_bad_config_is_a_clear_error(override, field, capsys):
    assert cli(["train", override]) == 2
    assert field in capsys.readouterr().err


def test_patch_starts_are_rendezvous_only():
    with pytest.raises(ValueError, match="env.patch_of"):
        load_config(["task=particle_assignment", "env.patch_of=50"])


@pytest.mark.slow
def test_patch_starts_change_training_but_not_the_evaluation_states(tmp_path):
    disc = train(_config(tmp_path / "disc", "train.iterations=2", "env.patch_of=0"), progress=False)
    patch = train(_config(tmp_path / "patch", "train.iterations=2", "env.patch_of=30"), progress=False)
    assert load_config([]).env.patch_of == 100  # the rendezvous default
    assert disc["history"][0]["train/loss"] != patch["history"][0]["train/loss"]
    expert = [[r for r in run["rows"] if r["policy"] == "centralized"] for run in (disc, patch)]
    assert expert[0] == expert[1]  # the final table's baselines ran from the same disc starts


def test_disc_configs_pass_no_start_and_others_pass_theirs():
    assert training_env_options(load_config([])) == {"patch_of": 100, "goal_hold": 20, "shield_labels": True}
    assert training_env_options(load_config(["env.patch_of=0", "env.goal_hold=0", "env.shield_labels=false",
                                             "curriculum=[]"])) == {}
    assert training_env_options(load_config(["env.start=mixed"])) == {"patch_of": 100, "start": "mixed", "goal_hold": 20,
                                                                 "shield_labels": True}


@pytest.mark.parametrize(("overrides", "rule"), [
    (["env.start=hexagon"], "dumbbell"),
    (["task=particle_assignment", "env.start=ring"], "the particle_assignment task has no start families"),
])
def test_bad_start_config_names_the_field_and_the_rule(overrides, rule):
    with pytest.raises(ValueError, match="env.start") as error:
        load_config(overrides)
    assert rule in str(error.value)


@pytest.mark.slow
def test_training_config_with_a_ring_start_builds_the_env_with_that_family(tmp_path, monkeypatch):
    built, make_env = [], run_module.make_env

    def recording_make_env(task, **kwargs):
        built.append(make_env(task, **kwargs))
        return built[-1]

    monkeypatch.setattr(run_module, "make_env", recording_make_env)
    train(_config(tmp_path, "train.iterations=1", "env.patch_of=0", "env.start=ring"), progress=False)
    assert [env.start for env in built] == ["ring"]
    env = built[0]
    positions = env.reset()[keys.POSITIONS]  # [num_envs, K, 2], all in the ring's outer band
    assert (positions.norm(dim=-1) >= env.swarm_radius / math.sqrt(3) - 1e-5).all()


def test_yaml_floats_in_exponent_form_are_floats():
    assert load_config(["train.lr=1e-3"]).train.lr == pytest.approx(1e-3)
    assert isinstance(load_config([]).train.lr, float)


@pytest.mark.slow
def test_evaluate_accepts_a_checkpoint_path(tmp_path, capsys):
    train(_config(tmp_path / "run", "train.iterations=1"), progress=False)
    code = cli(["evaluate", "--agents", "3", "--trials", "2", "--no-progress", "--out", str(tmp_path / "ev"),
                "--policies", f"centralized,{tmp_path / 'run' / 'policy.pt'}"])
    assert code == 0
    assert "policy.pt | 3 | 2 |" in capsys.readouterr().out


@pytest.mark.slow
def test_render_accepts_a_checkpoint_path(tmp_path):
    train(_config(tmp_path / "run", "train.iterations=1"), progress=False)
    gif = tmp_path / "learned.gif"
    assert cli(["render", "--policy", str(tmp_path / "run" / "policy.pt"), "--agents", "4", "--max-steps", "3",
                "--out", str(gif)]) == 0
    assert gif.is_file() and gif.with_suffix(".png").is_file()


@pytest.mark.slow
def test_evaluation_during_training_does_not_change_the_run(tmp_path):
    short = "env.params={horizon: 40}"  # episodes of an untrained policy end at the horizon
    quiet = train(_config(tmp_path / "a", "train.iterations=4", short), progress=False)["net"]
    watched = train(_config(tmp_path / "b", "train.iterations=4", short, "eval.interval=1", "eval.agents=[3,4]",
                            "eval.trials=2"), progress=False)
    assert "eval/convergence_rate_K4" in watched["history"][0]
    _assert_same_parameters(quiet, watched["net"])


@pytest.mark.slow
def test_resume_refuses_another_network(tmp_path):
    train(_config(tmp_path, "train.iterations=1"), progress=False)
    with pytest.raises(ValueError, match="hidden"):
        train(_config(tmp_path, "train.iterations=2", "model.hidden=[8]"), resume=True, progress=False)
    with pytest.raises(ValueError, match="does not exist"):
        train(_config(tmp_path / "nowhere", "train.iterations=2"), resume=True, progress=False)


@pytest.mark.parametrize(("override", "listed"), [
    ("train.zzbogus=1", "valid keys of train: iterations, lr, lr_schedule, grad_clip, threads"),
    ("zzbogus=1", "valid keys of the config: task, stage, init, seed, device, comm_size, env, model"),
    ("collector.prefetching=true", "valid keys of collector: steps_per_batch, beta, beta_decay, exploration"),
])
def test_an_unknown_config_key_lists_the_valid_keys_of_its_section(override, listed):
    with pytest.raises(ValueError, match=f"invalid config field {override.split('=')[0]}") as error:
        load_config([override])
    assert listed in str(error.value) and "\n" not in str(error.value)


def test_a_misspelt_value_names_no_key_list():
    with pytest.raises(ValueError, match="config field train.lr") as error:
        load_config(["train.lr=abc"])
    assert "valid keys" not in str(error.value)


def test_the_schema_gives_every_config_field_its_value_and_meaning(capsys):
    from omegaconf import OmegaConf

    from swarm_rl.trainers.schema import schema_rows

    cfg = load_config(["task=particle_assignment", "train.lr=0.01"])
    rows = {key: (value, meaning) for key, value, meaning in schema_rows(cfg)}
    leaves = {k for k in _leaf_keys(OmegaConf.to_container(cfg))}
    assert set(rows) == leaves  # every field, nothing else
    assert [key for key, (_, meaning) in rows.items() if not meaning] == []  # each documented in fields.py
    assert rows["train.lr"][0] == "0.01" and rows["task"][0] == "'particle_assignment'"
    assert "segments per update" in rows["buffer.batch_size"][1]
    cli(["train", "--schema", "collector.prefetch=false"])
    out = capsys.readouterr().out
    assert "collector.prefetch          False" in out and "buffer.updates" in out


def _leaf_keys(tree, prefix=""):
    for key, value in tree.items():
        if isinstance(value, dict) and key != "params":
            yield from _leaf_keys(value, f"{prefix}{key}.")
        else:
            yield f"{prefix}{key}"


def test_the_cosine_schedule_decays_to_zero_and_a_constant_run_resumes_only_constant(tmp_path):
    history = train(_config(tmp_path, "train.iterations=4", "train.lr_schedule=cosine", "train.lr=0.01"),
                    progress=False)["history"]
    rates = [m["train/lr"] for m in history]
    assert rates[0] == pytest.approx(0.01) and all(a > b for a, b in zip(rates, rates[1:])) and rates[-1] < 0.01 / 2
    constant = tmp_path / "constant"
    train(_config(constant, "train.iterations=1"), progress=False)
    with pytest.raises(ValueError, match="train.lr_schedule=constant"):
        train(_config(constant, "train.iterations=2", "train.lr_schedule=cosine"), resume=True, progress=False)


def test_an_imitation_stage_from_a_checkpoint_starts_from_its_policy_on_larger_swarms(tmp_path):
    first = tmp_path / "k3"
    trained = train(_config(first, "train.iterations=1"), progress=False)["net"]
    # the second stage names another architecture and observation: the checkpoint's win
    cfg = _config(tmp_path / "k5", f"init={first / 'policy.pt'}", "env.num_agents=5", "comm_size=7",
                  "model.hidden=[8]", "env.observe=[]", "train.iterations=1", "train.lr=1e-2")
    adopted = adopt_init(cfg)
    assert adopted.comm_size == 4 and list(adopted.model.hidden) == [16, 16]
    assert list(adopted.env.observe) == ["agent_ranges", "previous_action"]
    start, payload = initial_net(adopted, RendezvousEnv(num_agents=5, observe=list(adopted.env.observe)))
    assert payload is not None
    _assert_same_parameters(start, trained)
    result = train(cfg, progress=False)
    moved = [not torch.equal(a, b) for a, b in zip(trained.state_dict().values(),
                                                    result["net"].state_dict().values(), strict=True)]
    assert any(moved)  # trained on from the checkpoint's weights
    assert ckpt.load(tmp_path / "k5" / "policy.pt")["config"]["env"]["num_agents"] == 5


def test_an_init_checkpoint_of_another_task_is_refused_naming_the_field(tmp_path):
    first = tmp_path / "k3"
    train(_config(first, "train.iterations=1"), progress=False)
    cfg = _config(tmp_path / "pa", "task=particle_assignment", f"init={first / 'policy.pt'}")
    with pytest.raises(ValueError, match="task"):
        train(cfg, progress=False)
