import csv
import json
import math

import pytest
import torch
from PIL import Image

from swarm_rl import keys
from swarm_rl.cli import main
from swarm_rl.tasks import RendezvousEnv
from swarm_rl.evaluation import COLUMNS, evaluate, format_table, summarize, write_results
from swarm_rl.tasks import make_policy


def test_failures_count_against_convergence_and_are_excluded_from_time():
    row = summarize(torch.tensor([4.0, 6.0, math.nan, 8.0]))
    assert row["trials"] == 4 and row["successes"] == 3
    assert row["convergence_rate"] == 75.0
    assert row["mean_time"] == 6.0 and row["std_time"] == 2.0 and row["median_time"] == 6.0
    assert math.isnan(summarize(torch.tensor([math.nan, math.nan]))["mean_time"])


def test_p95_is_the_time_by_which_95_percent_of_all_trials_converged():
    times = torch.arange(1.0, 41.0)  # 40 trials: 38 must have converged
    assert summarize(times)["p95_time"] == 38.0
    times[[0, 5]] = math.nan  # 2 failures of 40 (5%): the last success is the 38th
    assert summarize(times)["p95_time"] == 40.0
    times[7] = math.nan  # 3 failures: 95% never converged
    assert math.isnan(summarize(times)["p95_time"])
    assert summarize(torch.tensor([3.0]))["p95_time"] == 3.0


def test_every_policy_sees_the_same_initial_states():
    seen = {}

    def recording_factory(name, env):
        policy = make_policy(name, env)

        def act(td):
            seen.setdefault(name, td[keys.POSITIONS].clone())
            return policy(td)

        return act

    evaluate(task="rendezvous", policies=["centralized", "circumcenter", "averaging"], agents=[6],
             trials=4, seed=3, make_policy=recording_factory, progress=False)
    assert torch.equal(seen["centralized"], seen["circumcenter"])
    assert torch.equal(seen["centralized"], seen["averaging"])


def test_evaluate_is_reproducible_and_seed_dependent():
    kwargs = {"task": "rendezvous", "policies": ["circumcenter"], "agents": [7], "trials": 5, "progress": False}
    a, b = evaluate(seed=0, **kwargs), evaluate(seed=0, **kwargs)
    assert a == b
    starts = [evaluate(seed=s, **kwargs)[0]["mean_time"] for s in range(4)]
    assert len(set(starts)) > 1


@pytest.mark.slow
def test_cli_evaluate_writes_csv_json_and_plot(tmp_path, capsys):
    out = tmp_path / "eval"
    code = main(["evaluate", "--task", "rendezvous", "--agents", "5,8", "--trials", "3", "--out", str(out),
                 "--no-progress"])
    assert code == 0
    with open(out / "results.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["policy"] for r in rows] == ["centralized", "circumcenter", "averaging"] * 2
    assert [int(r["num_agents"]) for r in rows] == [5, 5, 5, 8, 8, 8]
    assert set(COLUMNS) <= set(rows[0])
    for r in rows:
        assert 0.0 <= float(r["convergence_rate"]) <= 100.0 and int(r["trials"]) == 3
    centralized = [r for r in rows if r["policy"] == "centralized"]
    assert all(float(r["convergence_rate"]) == 100.0 and math.isfinite(float(r["mean_time"])) for r in centralized)
    assert json.loads((out / "results.json").read_text())[0]["policy"] == "centralized"
    with Image.open(out / "results.png") as image:
        assert image.size[0] > 300
    assert "| rendezvous | centralized | 5 | 3 | 100 |" in capsys.readouterr().out


def test_cli_evaluate_particle_assignment_defaults_to_the_expert(tmp_path):
    out = tmp_path / "pa"
    assert main(["evaluate", "--task", "particle_assignment", "--agents", "3", "--trials", "2",
                 "--out", str(out), "--no-progress"]) == 0
    rows = json.loads((out / "results.json").read_text())
    assert [(r["policy"], r["convergence_rate"]) for r in rows] == [("centralized", 100.0)]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["evaluate", "--policies", "centralized,telepathy", "--agents", "4", "--trials", "1"], "telepathy"),
        (["evaluate", "--task", "particle_assignment", "--policies", "circumcenter", "--agents", "4"], "circumcenter"),
        (["evaluate", "--env", "warp=2", "--agents", "4", "--trials", "1"], "warp"),
        (["evaluate", "--env", "d_lim=-1", "--agents", "4", "--trials", "1"], "d_lim"),
        (["evaluate", "--trials", "0", "--agents", "4"], "trials"),
        (["evaluate", "--hold-steps", "-1", "--agents", "4", "--trials", "1"], "hold_steps"),
        (["render", "--policy", "telepathy", "--agents", "4"], "telepathy"),
    ],
)
def test_cli_bad_input_is_a_clear_error(argv, message, tmp_path, capsys):
    assert main([*argv, "--out", str(tmp_path / "x")]) == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize("task", ["rendezvous", "particle_assignment"])
def test_cli_render_writes_an_animation_and_frames(task, tmp_path):
    gif = tmp_path / "episode.gif"
    assert main(["render", "--task", task, "--agents", "6", "--max-steps", "6", "--frames", "0,3,6",
                 "--out", str(gif)]) == 0
    with Image.open(gif) as image:
        assert image.n_frames >= 2
    with Image.open(gif.with_suffix(".png")) as image:
        assert image.size[0] > image.size[1]  # three panels side by side


def test_write_results_round_trips_nan(tmp_path):
    rows = [{"task": "rendezvous", "policy": "p", "num_agents": 3, **summarize(torch.tensor([math.nan]))}]
    paths = write_results(rows, tmp_path, plot=False)
    assert math.isnan(json.loads(paths["json"].read_text())[0]["mean_time"])


HOLD_TIME_FIELDS = ("trials", "successes", "convergence_rate", "mean_time", "std_time", "median_time", "p95_time")


def test_centralized_expert_holds_with_tiny_drift():
    rows = evaluate(task="rendezvous", policies=["centralized"], agents=[6], trials=7, seed=5, hold_steps=40,
                    progress=False)
    assert rows[0]["convergence_rate"] == 100.0
    assert rows[0]["hold_rate"] == 100.0 and rows[0]["met_rate"] == 100.0
    assert 0.0 < rows[0]["median_drift"] <= rows[0]["max_drift"] < 0.1  # limit: 0.5 d_lim = 0.5


def test_a_swarm_that_drives_away_after_meeting_does_not_hold():
    def drive_away_factory(name, env):
        expert = make_policy("centralized", env)

        def act(td):  # the expert until the goal, then everyone to its east sector
            td = expert(td)
            met = td["terminated"].reshape(-1, 1)  # [B, 1]
            return td.set(keys.ACTION, torch.where(met, 1, td[keys.ACTION]))

        return act

    rows = evaluate(task="rendezvous", policies=["away"], agents=[5], trials=4, seed=1, hold_steps=30,
                    make_policy=drive_away_factory, progress=False)
    assert rows[0]["convergence_rate"] == 100.0 and rows[0]["hold_rate"] == 0.0
    assert rows[0]["median_drift"] > 1.0


def test_hold_window_leaves_the_goal_statistics_alone_and_is_nan_without_it():
    kwargs = {"task": "rendezvous", "policies": ["circumcenter"], "agents": [8], "trials": 6, "seed": 4,
              "progress": False}
    plain, held = evaluate(**kwargs)[0], evaluate(hold_steps=25, **kwargs)[0]
    assert {f: plain[f] for f in HOLD_TIME_FIELDS} == {f: held[f] for f in HOLD_TIME_FIELDS}
    assert all(math.isnan(plain[f]) for f in ("hold_rate", "met_rate", "median_drift", "max_drift"))
    assert math.isfinite(held["hold_rate"])
    assert "hold %" not in format_table([plain]) and "hold %" in format_table([plain, held])


def test_evaluate_from_ring_starts_runs_and_differs_from_the_disc():
    seen = {}

    def recording_factory(name, env):
        policy = make_policy(name, env)

        def act(td):
            seen.setdefault(env.start, td[keys.POSITIONS].clone())
            return policy(td)

        return act

    kwargs = {"task": "rendezvous", "policies": ["centralized"], "agents": [12], "trials": 5, "seed": 2,
              "make_policy": recording_factory, "progress": False}
    disc, ring = evaluate(**kwargs), evaluate(env_kwargs={"start": "ring"}, **kwargs)
    assert ring[0]["convergence_rate"] == 100.0 and ring[0]["mean_time"] != disc[0]["mean_time"]
    inner = RendezvousEnv(num_agents=12, seed=0).swarm_radius / math.sqrt(3)  # the ring's hole
    assert (seen["ring"].norm(dim=-1) >= inner - 1e-5).all()
    assert (seen["disc"].norm(dim=-1) < inner).any()


def test_cli_evaluate_hold_steps_and_start_reach_the_results(tmp_path, capsys):
    out = tmp_path / "held"
    assert main(["evaluate", "--agents", "5", "--trials", "3", "--policies", "centralized", "--hold-steps", "20",
                 "--env", "start=ring", "--out", str(out), "--no-progress"]) == 0
    with open(out / "results.csv") as f:
        row = next(csv.DictReader(f))
    assert float(row["hold_rate"]) == 100.0 and float(row["max_drift"]) < 0.5
    assert json.loads((out / "results.json").read_text())[0]["met_rate"] == 100.0
    assert "| hold % | met % | drift med | drift max |" in capsys.readouterr().out


def test_particle_assignment_holds_on_its_own_goal():
    rows = evaluate(task="particle_assignment", policies=["centralized"], agents=[3], trials=5, seed=2,
                    hold_steps=15, progress=False)
    assert rows[0]["convergence_rate"] == 100.0 and rows[0]["met_rate"] == 100.0  # every target stays covered
    assert rows[0]["hold_rate"] == 100.0 and rows[0]["max_drift"] < 0.5


@pytest.mark.slow
def test_evaluate_on_two_workers_gives_the_serial_rows_bit_for_bit():
    from swarm_rl.modules.policy import DistributedPolicyNet
    from swarm_rl.trainers.loop import PolicyByName
    from swarm_rl.transforms import Faults

    from swarm_rl.io.checkpoint import load, observed_blocks

    torch.manual_seed(0)
    observe = observed_blocks(load("checkpoints/rendezvous_n25.pt"))  # one env for both networks
    like = RendezvousEnv(num_agents=4, batch_size=[1], observe=observe)
    net = DistributedPolicyNet(obs_dim=like.observation_dim, num_bins=9, comm_size=3, hidden=[8],
                               block_scales=like.observation_scales)  # picklable policy factory
    common = dict(task="rendezvous", policies=["centralized", "learned", "checkpoints/rendezvous_n25.pt"],
                  agents=[4, 7], trials=3, seed=5, env_kwargs={"horizon": 40}, make_policy=PolicyByName(net),
                  deterministic=False,
                  faults=Faults(message_dropout=0.3), hold_steps=4, progress=False)
    serial = evaluate(**common)
    parallel = evaluate(**common, workers=2)
    assert [(r["num_agents"], r["policy"]) for r in parallel] == [(4, p) for p in common["policies"]] + [
        (7, p) for p in common["policies"]]
    for a, b in zip(serial, parallel, strict=True):
        assert a.keys() == b.keys()
        assert all(a[c] == b[c] or (a[c] != a[c] and b[c] != b[c]) for c in a)  # NaN == NaN here
    assert any(r["convergence_rate"] < 100 for r in serial)  # the learned (random) net fails: rows differ


@pytest.mark.parametrize("value", ["0", "-2", "two"])
def test_cli_workers_must_be_auto_or_a_positive_integer(value, capsys):
    with pytest.raises(SystemExit):
        main(["evaluate", "--workers", value])
    assert "--workers" in capsys.readouterr().err


def test_auto_workers_stay_in_process_for_a_small_evaluation_and_use_every_core_for_a_large_one(monkeypatch):
    from swarm_rl import parallel

    monkeypatch.setattr(parallel, "available_cpus", lambda: 4)
    assert parallel.worker_count("auto", work=parallel.POOL_MIN_WORK - 1) == 1
    assert parallel.worker_count("auto", work=parallel.POOL_MIN_WORK) == 4
    assert parallel.worker_count("auto") == 4 and parallel.worker_count(3, work=1) == 3


def test_a_bad_hold_window_is_refused_before_any_worker_starts():
    with pytest.raises(ValueError, match="hold_steps must be an integer >= 0"):
        evaluate(task="rendezvous", policies=["centralized", "circumcenter"], agents=[3], trials=1, hold_steps=-1,
                 workers=2, progress=False)


def _parent_pid(_item) -> int:
    import os

    return os.getppid()


def test_worker_processes_start_from_a_forkserver_unless_the_user_chose_fork():
    """torchrl sets ``spawn`` when imported; the package's workers (and torchrl's, which
    follow the global method) then start from a forkserver, not from this process, while a
    ``fork`` set by the user stays."""
    import multiprocessing
    import os

    from swarm_rl.parallel import ordered_map, start_method

    previous = multiprocessing.get_start_method(allow_none=True)
    try:
        multiprocessing.set_start_method("spawn", force=True)
        assert start_method() == "forkserver" == multiprocessing.get_start_method()
        parents = ordered_map(_parent_pid, [0, 1], workers=2)
        assert os.getpid() not in parents  # forked by the server, not by this process
        multiprocessing.set_start_method("fork", force=True)
        assert start_method() == "fork"
    finally:
        multiprocessing.set_start_method(previous, force=True)


def test_sweep_runs_fork_only_from_a_server_with_the_kernels_a_fresh_run_pins(monkeypatch):
    """The tests pin the kernels before torch starts (as the CLI does), so the package's
    forkserver computes as a fresh ``swarm-rl train``; once the environment asks for other
    kernels, a sweep's runs start as fresh interpreters instead."""
    from swarm_rl import numerics
    from swarm_rl.parallel import forks_pinned

    if numerics.pinned_environment() != numerics.environment():
        pytest.skip("this platform or SWARM_RL_NUMERICS leaves the kernels unpinned")
    assert forks_pinned()
    monkeypatch.setenv("ATEN_CPU_CAPABILITY", "default")
    assert not forks_pinned()
    monkeypatch.delenv("ATEN_CPU_CAPABILITY")  # a fresh process would pin it again
    assert numerics.pinned_environment()["ATEN_CPU_CAPABILITY"] == numerics.PINNED["ATEN_CPU_CAPABILITY"]
    assert forks_pinned()
