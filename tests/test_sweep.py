"""``swarm-rl sweep``: a sweep config expands to validated runs with fixed folder names; each
run trains exactly as ``swarm-rl train`` (on the local pool and on a Ray cluster the test
starts on 127.0.0.1); a rerun skips finished runs and resumes interrupted ones, also after
its Ray worker was killed; the reproduce comm sweep trains through it unchanged. On the
same cluster, Ray collection workers train as the local ones."""

from __future__ import annotations

import csv
import json
import os
import signal
import time

import pytest
import torch
from omegaconf import OmegaConf

from swarm_rl.cli import main
from swarm_rl.reproduce import comm_sweep
from swarm_rl.reproduce.common import Settings
from swarm_rl.reproduce.training import COMM_SWEEP, member_path, member_sweep
from swarm_rl.sweep import expand, load_sweep, parse_sweep, run_sweep
from swarm_rl.sweep.run import state
from swarm_rl.io import checkpoint as ckpt
from swarm_rl.tasks.base import CONFIG_DIR
from swarm_rl.trainers.config import load_config
from swarm_rl.trainers.dagger import train

pytestmark = pytest.mark.xdist_group("sweep_runs")  # one worker builds the module's fixtures once

TINY = [
    "env.num_agents=3", "env.num_envs=4",
    "collector.prefetch=false", "env.params={horizon: 40}", "collector.steps_per_batch=12",
    "loss.segment_length=3", "buffer.updates=4",
    "model.hidden=[16,16]", "eval.interval=0", "eval.final_agents=[3]", "eval.final_trials=2",
    "eval.baselines=[]", "logger.backend=none", "buffer.capacity=20", "buffer.batch_size=4", "curriculum=[]",
]
ITERATIONS = 4
HANG_S = 600  # a guard against a hung Ray run, not a speed limit: a loaded 2-core machine takes minutes


def _tiny_sweep(tmp_path, *extra, axes="{seed: [0, 1], comm_size: [3]}"):
    path = tmp_path / "tiny.yaml"
    overrides = ", ".join(json.dumps(o) for o in [*TINY, f"train.iterations={ITERATIONS}", *extra])
    path.write_text(f"overrides: [{overrides}]\naxes: {axes}\nname: n{{comm_size}}_seed{{seed}}\n")
    return path


def _weights(path):
    return ckpt.load(path)["state_dict"]


def _assert_same_weights(a, b):
    assert a.keys() == b.keys()
    for name in a:
        assert torch.equal(a[name], b[name]), name


def _summary(out):
    with open(out / "summary.csv") as f:
        return list(csv.DictReader(f))


# ----- config expansion and validation ------------------------------------------------

def test_axes_expand_to_every_combination_first_axis_outermost(tmp_path):
    sweep = parse_sweep({"overrides": ["train.iterations=5"], "axes": {"seed": [0, 1], "comm_size": [2, 0, 25]},
                         "name": "n{comm_size}_seed{seed}"})
    runs = expand(sweep, tmp_path)
    assert [r.name for r in runs] == ["n2_seed0", "n0_seed0", "n25_seed0", "n2_seed1", "n0_seed1", "n25_seed1"]
    assert runs[1].overrides == ("train.iterations=5", "seed=0", "comm_size=0", f"logger.out_dir={tmp_path / 'n0_seed0'}")
    assert runs[1].out_dir == tmp_path / "n0_seed0"
    assert runs[5].config["comm_size"] == 25 and runs[5].config["seed"] == 1
    assert runs[5].config["train"]["iterations"] == 5
    assert runs[5].config["env"] == load_config(["task=rendezvous"]).env  # no base: configs/<task>.yaml


def test_default_run_names_join_each_axis_leaf_and_value(tmp_path):
    sweep = parse_sweep({"axes": {"task": ["rendezvous", "particle_assignment"], "model.hidden": [[8], [4, 4]]}})
    runs = expand(sweep, tmp_path)
    assert [r.name for r in runs] == ["taskrendezvous_hidden[8]", "taskrendezvous_hidden[4, 4]",
                                      "taskparticle_assignment_hidden[8]", "taskparticle_assignment_hidden[4, 4]"]
    assert runs[3].config["task"] == "particle_assignment" and runs[3].config["model"]["hidden"] == [4, 4]
    assert runs[3].config["env"]["num_agents"] == load_config(["task=particle_assignment"]).env.num_agents


@pytest.mark.parametrize(("data", "message"), [
    ({"axes": {"seed": [0]}, "seeds": [1]}, "unknown field 'seeds'"),
    ({"overrides": ["seed=1"]}, "field axes must map"),
    ({"axes": {"seed": 3}}, "field axes.seed must be a non-empty list"),
    ({"axes": {"seed": []}}, "field axes.seed must be a non-empty list"),
    ({"axes": {"seed": [1, 1]}}, "field axes.seed must not repeat"),
    ({"axes": {"seed": [0]}, "overrides": "seed=1"}, "field overrides must be a list of key=value"),
    ({"axes": {"seed": [0]}, "overrides": ["seed"]}, "field overrides must be a list of key=value"),
    ({"axes": {"seed": [0, 1]}, "name": "n{comm_size}"}, "field name may only use the axes {seed}"),
    ({"axes": {"seed": [0, 1], "comm_size": [2]}, "name": "n{comm_size}"}, "field name gives the folder 'n2' to two"),
    ({"axes": {"seed": [0]}, "name": "../x{seed}"}, "field name must give a plain folder name"),
    ({"axes": {"seed": [0]}, "name": "s{seed:q}"}, "field name cannot name the run {'seed': 0}"),
    ({"axes": {1: [0]}}, "field axes must have config keys (strings)"),
    ({"axes": {"env.seed": [0], "seed": [1]}}, "must not have two keys ending in the same name"),
    ({"axes": {"seed": [0]}, "overrides": ["logger.out_dir=/tmp/x"]}, "logger.out_dir is set by the sweep"),
    ({"axes": {"comm_size": [2, -1]}}, "run comm_size-1: config field comm_size must be >= 0"),
    ({"axes": {"bogus": [1]}}, "invalid config field bogus"),
    ({"axes": {"seed": [0]}, "overrides": ["train.lr=fast"]}, "invalid config field train.lr"),
    ({"axes": {"seed": [0]}, "base": "missing.yaml"}, "field base: no file 'missing.yaml'"),
])
def test_a_bad_sweep_config_is_one_line_naming_the_field(tmp_path, data, message):
    with pytest.raises(ValueError, match="^sweep") as error:
        expand(parse_sweep(data, folder=tmp_path), tmp_path / "out")
    assert message in str(error.value) and "\n" not in str(error.value)


def test_a_bad_sweep_file_is_an_error_naming_it(tmp_path, capsys):
    assert main(["sweep", str(tmp_path / "nope.yaml"), "--dry-run"]) == 2
    assert "nope.yaml' does not exist" in capsys.readouterr().err
    (tmp_path / "bad.yaml").write_text("axes: [seed\n")
    assert main(["sweep", str(tmp_path / "bad.yaml"), "--dry-run"]) == 2
    assert "bad.yaml' is not valid YAML" in capsys.readouterr().err
    (tmp_path / "ok.yaml").write_text("axes: {seed: [0]}\n")
    assert main(["sweep", str(tmp_path / "ok.yaml"), "--jobs", "2", "--backend", "ray"]) == 2
    assert "--jobs" in capsys.readouterr().err
    assert main(["sweep", str(tmp_path / "ok.yaml"), "--address", "127.0.0.1:1"]) == 2
    assert "--address needs --backend ray" in capsys.readouterr().err


@pytest.mark.slow
def test_shipped_comm_size_sweep_is_the_reproduce_sweep_of_the_old_configs(tmp_path):
    runs = expand(load_sweep(COMM_SWEEP), tmp_path)
    assert [r.name for r in runs] == [f"n{n}_seed{s}" for s in comm_sweep.FULL["seeds"] for n in comm_sweep.SIZES]
    assert [r.name for r in expand(member_sweep(seeds=comm_sweep.FULL["seeds"], sizes=comm_sweep.SIZES), tmp_path)] \
        == [r.name for r in runs]
    base = OmegaConf.load(CONFIG_DIR / "sweep_rendezvous.yaml")
    for run in runs:  # the config reproduce built before it trained through the sweep
        old = load_config([f"comm_size={run.values['comm_size']}", f"seed={run.values['seed']}",
                           f"logger.out_dir={run.out_dir}"], base=base)
        assert run.config == OmegaConf.to_container(old)


# ----- running a sweep ------------------------------------------------------------------

@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory):
    """The tiny sweep, 2 runs on 2 local processes, and one run trained in this process."""
    tmp = tmp_path_factory.mktemp("sweep")
    config, out = _tiny_sweep(tmp), tmp / "out"
    assert main(["sweep", str(config), "--out", str(out), "--jobs", "2"]) == 0
    cfg = load_config([*TINY, f"train.iterations={ITERATIONS}", "seed=1", "comm_size=3",
                       f"logger.out_dir={tmp / 'train'}"])
    train(cfg, progress=False)
    return {"config": config, "out": out, "train": tmp / "train"}


@pytest.mark.slow
def test_local_sweep_trains_each_run_as_swarm_rl_train(local_sweep):
    out = local_sweep["out"]
    rows = _summary(out)
    assert [(r["run"], r["seed"], r["comm_size"], r["status"], r["attempt"]) for r in rows] == [
        ("n3_seed0", "0", "3", "done", "1"), ("n3_seed1", "1", "3", "done", "1")]
    for row in rows:
        table = list(csv.DictReader(open(row["table"])))
        (learned,) = [t for t in table if t["policy"] == "learned"]
        assert float(row["cr_K3"]) == float(learned["convergence_rate"])
        assert ckpt.load(out / row["run"] / "checkpoint.pt")["iteration"] == ITERATIONS
    _assert_same_weights(_weights(out / "n3_seed1" / "policy.pt"), _weights(local_sweep["train"] / "policy.pt"))
    with pytest.raises(AssertionError):  # another seed is another policy
        _assert_same_weights(_weights(out / "n3_seed0" / "policy.pt"), _weights(out / "n3_seed1" / "policy.pt"))


def test_rerun_skips_finished_runs(local_sweep, capsys):
    out = local_sweep["out"]
    stamps = {p: p.stat().st_mtime_ns for p in out.glob("*/done.json")}
    assert len(stamps) == 2
    assert main(["sweep", str(local_sweep["config"]), "--out", str(out)]) == 0
    assert "2 runs: 2 done already, 0 to resume, 0 to start" in capsys.readouterr().out
    assert {p: p.stat().st_mtime_ns for p in out.glob("*/done.json")} == stamps
    assert [r["status"] for r in _summary(out)] == ["done", "done"]


@pytest.mark.slow
def test_an_interrupted_run_resumes_from_its_checkpoint_to_the_same_policy(local_sweep, tmp_path):
    out = tmp_path / "out"
    runs = expand(load_sweep(local_sweep["config"]), out)
    # a run killed after batch 2 of 4: its folder holds the checkpoint of batch 2, no marker
    train(load_config([*runs[1].overrides[:-1], "train.iterations=2", f"logger.out_dir={runs[1].out_dir}"]),
          progress=False)
    assert [state(r) for r in runs] == ["new", "resume"]
    result = run_sweep(runs[1:], out, jobs=1, log=lambda *_: None)
    assert result["results"]["n3_seed1"]["resumed_from"] == 2
    _assert_same_weights(_weights(runs[1].out_dir / "policy.pt"), _weights(local_sweep["out"] / "n3_seed1" / "policy.pt"))


def test_a_folder_of_another_config_is_refused(local_sweep, tmp_path, capsys):
    changed = _tiny_sweep(tmp_path, "train.lr=0.01")
    assert main(["sweep", str(changed), "--out", str(local_sweep["out"])]) == 2
    err = capsys.readouterr().err
    assert "holds a run of another config (train.lr: 0.01 here, 0.003 there)" in err and "n3_seed0" in err


@pytest.mark.slow
def test_a_failing_run_is_reported_and_the_others_finish(local_sweep, tmp_path, capsys):
    out = tmp_path / "out"
    runs = expand(load_sweep(local_sweep["config"]), out)
    runs[0].out_dir.mkdir(parents=True)
    (runs[0].out_dir / "checkpoint.pt").write_text("not a checkpoint")
    runs[1].out_dir.mkdir(parents=True)
    for name in ("done.json", "run.json"):  # a finished copy of the other run
        (runs[1].out_dir / name).write_bytes((local_sweep["out"] / "n3_seed1" / name).read_bytes())
    assert main(["sweep", str(local_sweep["config"]), "--out", str(out), "--jobs", "1"]) == 2
    assert "1 of 2 sweep runs failed (first: n3_seed0: ValueError:" in capsys.readouterr().err
    assert [(r["status"], r["error"][:11]) for r in _summary(out)] == [("failed", "ValueError:"), ("done", "")]


@pytest.mark.slow
def test_reproduce_trains_a_missing_member_through_the_sweep_as_before(tmp_path):
    settings = Settings(quick=True, progress=False, sweep_dir=tmp_path / "none")
    paths = comm_sweep.members(tmp_path, settings, {"seeds": (1,), "iterations": 2}, sizes=(2,))
    assert paths == {"n2_seed1": member_path(2, 1, tmp_path / "comm_sweep" / "checkpoints")}
    run_dir = tmp_path / "comm_sweep" / "quick_runs" / "n2_seed1"
    assert (run_dir / "done.json").is_file() and not (run_dir / "checkpoint.pt").exists()
    # what reproduce ran in-process before: the sweep base config, 2 batches
    old = load_config(["comm_size=2", "seed=1", f"logger.out_dir={tmp_path / 'old'}", "train.iterations=2"],
                      base=OmegaConf.load(CONFIG_DIR / "sweep_rendezvous.yaml"))
    train(old, progress=False)
    _assert_same_weights(_weights(paths["n2_seed1"]), _weights(tmp_path / "old" / "policy.pt"))


# ----- the Ray backends (sweep and collector) against one local cluster on 127.0.0.1 ----------

RAY_TINY = [  # two remote collectors of 2 swarms each, a beta that decays
    "env.num_agents=3", "env.num_envs=4",
    "collector.prefetch=false", "collector.steps_per_batch=6", "loss.segment_length=3", "buffer.updates=4",
    "model.hidden=[16,16]", "comm_size=4", "eval.interval=0", "eval.final_agents=[3]", "eval.final_trials=2",
    "eval.baselines=[]", "logger.backend=none", "collector.workers=2", "train.iterations=3",
    "collector.beta=1.0", "collector.beta_decay=0.5",
]

@pytest.fixture(scope="module")
def ray_cluster():
    ray = pytest.importorskip("ray")
    context = ray.init(address="local", num_cpus=2, include_dashboard=False, _node_ip_address="127.0.0.1",
                       log_to_driver=False)
    yield context.address_info["gcs_address"]
    ray.shutdown()


@pytest.mark.slow
def test_a_ray_sweep_from_the_command_line_retries_a_killed_worker_and_trains_as_swarm_rl_train(ray_cluster,
                                                                                                 tmp_path, start_cli):
    iterations = 12
    out = tmp_path / "out"
    config = _tiny_sweep(tmp_path, "logger.checkpoint_interval=1", f"train.iterations={iterations}",
                         axes="{seed: [2], comm_size: [3]}")
    (run,) = expand(load_sweep(config), out)
    driver = start_cli(["sweep", str(config), "--out", str(out), "--backend", "ray", "--address", ray_cluster])
    try:
        deadline = time.time() + HANG_S
        checkpoint = run.out_dir / "checkpoint.pt"
        while not (checkpoint.exists() and ckpt.load(checkpoint)["iteration"] >= 3):
            if time.time() > deadline or not driver.is_alive():
                pytest.fail(f"the ray run wrote no checkpoint of iteration 3 ({driver.exitcode=})")
            time.sleep(0.2)
        os.kill(json.loads((run.out_dir / "run.json").read_text())["pid"], signal.SIGKILL)
        driver.join(timeout=HANG_S)
    finally:
        driver.kill()
        driver.join()
    assert driver.exitcode == 0, "the sweep failed: its error is in the test's captured stderr"
    (row,) = _summary(out)
    assert (row["run"], row["status"], row["attempt"]) == ("n3_seed2", "done", "2")
    assert 3 <= int(row["resumed_from"]) < iterations, "the run was not killed mid-way"
    straight = tmp_path / "straight"
    train(load_config([*run.overrides[:-1], f"logger.out_dir={straight}"]), progress=False)
    _assert_same_weights(_weights(run.out_dir / "policy.pt"), _weights(straight / "policy.pt"))


def test_a_run_folder_written_before_a_config_field_existed_is_still_the_same_run(local_sweep, tmp_path):
    out = tmp_path / "out"
    runs = expand(load_sweep(local_sweep["config"]), out)
    run_file = runs[0].out_dir / "run.json"
    runs[0].out_dir.mkdir(parents=True)
    older = json.loads(json.dumps({"config": runs[0].config}))
    del older["config"]["loss"]["hold_weight"]  # a field added later, at its default
    run_file.write_text(json.dumps(older))
    assert state(runs[0]) == "new"
    older["config"]["loss"]["hold_weight"] = 0.5  # but another value is another run
    run_file.write_text(json.dumps(older))
    with pytest.raises(ValueError, match="loss.hold_weight: 1.0 here, 0.5 there"):
        state(runs[0])


@pytest.mark.slow
def test_ray_collection_workers_train_exactly_as_the_local_workers(ray_cluster, tmp_path):
    import ray

    remote = train(load_config([*RAY_TINY, "collector.backend=ray", f"collector.ray_address={ray_cluster}",
                                f"logger.out_dir={tmp_path / 'ray'}"]), progress=False)
    assert ray.is_initialized()  # the run leaves the cluster it joined running
    local = train(load_config([*RAY_TINY, f"logger.out_dir={tmp_path / 'local'}"]), progress=False)
    assert [m["collect/beta"] for m in remote["history"]] == [1.0, 0.5, 0.25]
    assert [m["train/loss"] for m in remote["history"]] == [m["train/loss"] for m in local["history"]]
    for x, y in zip(remote["net"].state_dict().values(), local["net"].state_dict().values(), strict=True):
        assert torch.equal(x, y)
