import csv
import json
import math

import pytest
import torch
from PIL import Image

from swarm_rl import keys
from swarm_rl.cli import main
from swarm_rl.evaluation import COLUMNS, evaluate, summarize, write_results
from swarm_rl.experts import make_policy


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
