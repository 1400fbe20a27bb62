"""The task registry: every command takes every registered task, and nothing outside the
task files tests a task's name."""

from __future__ import annotations

import ast
import json
from pathlib import Path

import pytest

from swarm_rl.cli import main
from swarm_rl.tasks import ENV_FAULTS, LawSpec, Task, get_task, make_env, task_names
from swarm_rl.tasks.rendezvous import TASK as RENDEZVOUS

PACKAGE = Path(__file__).resolve().parents[1] / "swarm_rl"
TINY = ["env.num_agents=4", "env.num_envs=2",
        "collector.prefetch=false", "env.params={horizon: 40}", "collector.steps_per_batch=6",
        "loss.segment_length=3", "buffer.updates=4",
        "model.hidden=[8]", "comm_size=2", "train.iterations=2", "eval.interval=0", "eval.final_agents=[4]",
        "eval.final_trials=2", "eval.workers=1", "eval.shield=false", "logger.backend=none", "env.patch_of=0",
        "buffer.capacity=0", "curriculum=[]"]


def test_swarm_rl_tasks_lists_the_three_tasks(capsys):
    assert main(["tasks"]) == 0
    assert capsys.readouterr().out.split() == ["rendezvous", "particle_assignment", "guided_navigation"]
    assert main(["tasks", "--long"]) == 0
    lines = capsys.readouterr().out.strip().split("\n")
    assert [line.split("\t")[0] for line in lines] == task_names() and "t_GN" in lines[2]


def test_an_unknown_task_is_a_one_line_error_listing_the_tasks(capsys):
    with pytest.raises(SystemExit):
        main(["evaluate", "--task", "flocking"])
    err = capsys.readouterr().err
    assert "rendezvous, particle_assignment, guided_navigation" in err and "'flocking'" in err
    with pytest.raises(ValueError, match="task must be one of"):
        get_task("flocking")


@pytest.mark.slow
@pytest.mark.parametrize("task", task_names())
def test_every_command_runs_on_every_task(task, tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["train", f"task={task}", *TINY, f"logger.out_dir={run}", "--no-progress"]) == 0
    policy = run / "policy.pt"
    assert main(["evaluate", "--task", task, "--policies", f"centralized,{policy}", "--agents", "4", "--trials", "2",
                 "--out", str(tmp_path / "eval"), "--workers", "1", "--no-progress"]) == 0
    rows = json.loads((tmp_path / "eval" / "results.json").read_text())
    assert {r["task"] for r in rows} == {task} and len(rows) == 2
    assert main(["render", "--task", task, "--policy", str(policy), "--agents", "4", "--max-steps", "3",
                 "--out", str(tmp_path / "episode.gif")]) == 0
    assert (tmp_path / "episode.png").stat().st_size > 0
    assert main(["export", str(policy), "--out", str(tmp_path / "agent.pt")]) == 0
    meta = json.loads((tmp_path / "agent.pt.json").read_text())
    assert meta["task"] == task
    assert meta["observation_blocks"] == [*get_task(task).observation_blocks, *meta["observe"]]
    assert meta["obs_dim"] == meta["num_bins"] * len(meta["observation_blocks"])


@pytest.mark.parametrize("task", task_names())
def test_each_task_record_matches_its_env(task):
    record = get_task(task)
    env = make_env(task, num_agents=5, batch_size=[2], seed=0)
    assert env.task == task and record.env is type(env)
    assert env.observation_dim == env.num_bins * len(record.observation_blocks)
    state = env.reset()["state"]
    assert set(record.critic_points) <= set(state.keys())
    per_agent = {name for name in state.keys() if name not in record.swarm_state}
    assert set(record.swarm_state) <= set(state.keys())
    assert all(state[name].shape[1] == 5 for name in per_agent)  # [B, K, ...]
    assert all(key in env.reset().keys(True) for key in record.landmarks)
    assert set(record.env_faults) <= set(ENV_FAULTS)


def test_a_task_record_is_validated():
    with pytest.raises(ValueError, match="expert's name"):
        Task(name="rendezvous", env=RENDEZVOUS.env, expert=RENDEZVOUS.expert,
             baselines={"centralized": RENDEZVOUS.expert})
    with pytest.raises(ValueError, match="unknown env_faults"):
        Task(name="rendezvous", env=RENDEZVOUS.env, expert=RENDEZVOUS.expert,
             env_faults=frozenset({"agent_failure", "sandstorm"}))
    with pytest.raises(ValueError, match="supports_failures"):
        Task(name="rendezvous", env=RENDEZVOUS.env, expert=LawSpec(len, ()), env_faults=frozenset())


def _task_name_tests(path: Path, names: set[str]) -> list[str]:
    """``x == "rendezvous"``, ``x in ("rendezvous", ...)`` and the like in one file."""
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if not isinstance(node, ast.Compare):
            continue
        for side in [node.left, *node.comparators]:
            values = side.elts if isinstance(side, (ast.Tuple, ast.List, ast.Set)) else [side]
            if any(isinstance(v, ast.Constant) and v.value in names for v in values):
                found.append(f"{path}:{node.lineno}")
    return found


def test_no_task_name_is_tested_outside_the_task_files():
    names = set(task_names())
    offenders = [hit for path in PACKAGE.rglob("*.py") if path.parent.name != "tasks"
                 for hit in _task_name_tests(path, names)]
    assert not offenders, "task-name tests outside swarm_rl/tasks: " + ", ".join(offenders)


def test_the_scan_finds_a_planted_task_name_test(tmp_path):
    planted = tmp_path / "planted.py"
    planted.write_text('def f(task):\n    return task == "particle_assignment" or task in ("rendezvous",)\n')
    assert len(_task_name_tests(planted, set(task_names()))) == 2


def test_law_params_must_be_fields_of_the_records():
    with pytest.raises(ValueError, match=r"\['eps'\] are not fields of BinGeometry or Gains"):
        LawSpec(len, (), params=("d_lim", "eps"))


class _EntryPoint:
    def __init__(self, name, obj):
        self.name, self.value, self.obj = name, f"plugin:{name}", obj

    def load(self):
        if isinstance(self.obj, Exception):
            raise self.obj
        return self.obj


def test_entry_points_load_once_and_a_broken_one_is_named_after_the_others(monkeypatch):
    from swarm_rl.tasks import registry

    impostor = Task(name="rendezvous", env=RENDEZVOUS.env, expert=RENDEZVOUS.expert, env_faults=RENDEZVOUS.env_faults)
    points = [_EntryPoint("broken", ImportError("no module named plugin")), _EntryPoint("junk", 42),
              _EntryPoint("clash", impostor), _EntryPoint("same", RENDEZVOUS)]
    monkeypatch.setattr(registry, "entry_points", lambda group: points)
    monkeypatch.setattr(registry, "_plugins_loaded", False)
    with pytest.raises(ValueError) as error:
        registry.task_names()
    message = str(error.value)
    assert "'broken'" in message and "no module named plugin" in message
    assert "'junk'" in message and "not a swarm_rl.tasks.Task" in message
    assert "'clash'" in message and "already registered" in message  # a built-in is never replaced
    assert "'same'" not in message  # registering the very same record again is no clash
    assert get_task("rendezvous") is RENDEZVOUS
    assert registry.task_names() == ["rendezvous", "particle_assignment", "guided_navigation"]  # loaded once
