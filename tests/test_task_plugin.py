"""A fourth task written from docs/tasks.md alone, run through DAgger and evaluate.

"homing": K agents must all come within eps of a home point that every agent sees in its
own bins. The task is the guide's code block "A whole task in one file", executed as it is
written there (so the guide cannot drift from working code); the test registers it, trains
and evaluates it, and runs it at K = 1,000 on the sparse layout.
"""

from __future__ import annotations

import re
import types
from pathlib import Path

import pytest
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

from swarm_rl import keys
from swarm_rl.cli import main
from swarm_rl.evaluation import evaluate
from swarm_rl.evaluation.policies import load_learned_policy
from swarm_rl.reproduce import Settings, reproduce
from swarm_rl.tasks import LawSpec, Task, get_task, make_env, register, task_names, unregister
from swarm_rl.trainers import train
from swarm_rl.trainers.config import load_config

GUIDE = Path(__file__).resolve().parents[1] / "docs" / "tasks.md"


def guide_module() -> types.ModuleType:
    """The guide's "A whole task in one file" block, run as a module."""
    section = GUIDE.read_text().split("### A whole task in one file", 1)[1]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    module = types.ModuleType("homing_from_the_guide")
    exec(compile(code, f"{GUIDE}:homing", "exec"), module.__dict__)
    return module


GUIDE_TASK = guide_module()
HomingEnv, HOMING, homing_law = GUIDE_TASK.HomingEnv, GUIDE_TASK.HOMING, GUIDE_TASK.homing_law


@pytest.fixture
def homing():
    register(HOMING)  # Step 4: register it
    yield HOMING
    unregister("homing")


def test_a_registered_task_is_listed_and_built_by_name(homing, capsys):
    assert "homing" in task_names() and get_task("homing") is homing
    assert main(["tasks"]) == 0
    assert capsys.readouterr().out.split() == task_names()


@pytest.mark.slow
def test_the_fourth_task_trains_with_dagger_and_evaluates(homing, tmp_path):
    cfg = load_config(["task=homing", "env.num_agents=4", "env.num_envs=3", "collector.steps_per_batch=12",
                       "loss.segment_length=3", "buffer.updates=4", "model.hidden=[16]", "comm_size=2",
                       "train.iterations=3", "eval.interval=0", "eval.final_agents=[4]", "eval.final_trials=3",
                       "eval.workers=1", "logger.backend=none", f"logger.out_dir={tmp_path}"])
    assert list(cfg.eval.baselines) == ["centralized"]  # a task without a config: its own laws
    train(cfg, progress=False)
    rows = evaluate(task="homing", policies=["centralized", str(tmp_path / "policy.pt")], agents=[4, 6], trials=3,
                    seed=5, progress=False, workers=1)
    expert = [r for r in rows if r["policy"] == "centralized"]
    assert [r["num_agents"] for r in expert] == [4, 6]
    assert all(r["convergence_rate"] == 100.0 for r in expert)
    assert {r["policy"] for r in rows} == {"centralized", str(tmp_path / "policy.pt")}
    report = reproduce(tmp_path / "report", settings=Settings(quick=True, progress=False, task="homing",
                                                              policies={"learned": tmp_path / "policy.pt"}))
    text = report.read_text()
    assert "## Task homing" in text and "| K | trials | centralized | learned |" in text
    assert (tmp_path / "report" / "task_homing" / "performance.png").is_file()


def test_a_task_record_rejects_an_env_of_another_task():
    with pytest.raises(ValueError, match="task = 'homing'"):
        Task(name="roaming", env=HomingEnv, expert=LawSpec(homing_law, (keys.POSITIONS,)))


def test_registering_a_second_task_of_a_name_is_an_error(homing):
    with pytest.raises(ValueError, match="already registered"):
        register(Task(name="homing", env=HomingEnv, expert=LawSpec(homing_law, (keys.POSITIONS,))))


@pytest.mark.slow
def test_the_fourth_task_runs_at_a_thousand_agents_on_neighbour_lists(homing, tmp_path):
    cfg = load_config(["task=homing", "env.num_agents=4", "env.num_envs=3", "collector.steps_per_batch=12",
                       "loss.segment_length=3", "buffer.updates=4", "model.hidden=[16]", "comm_size=2",
                       "train.iterations=2", "eval.interval=0", "eval.final_agents=[4]", "eval.final_trials=2",
                       "eval.workers=1", "logger.backend=none", f"logger.out_dir={tmp_path}",
                       "collector.prefetch=false"])
    train(cfg, progress=False)
    env = make_env("homing", num_agents=1000, batch_size=[1], seed=0, expert_labels=True)
    assert env.sparse  # neighbours="auto" turns sparse at this size
    dense = make_env("homing", num_agents=1000, batch_size=[1], seed=0, expert_labels=True, neighbours="dense")
    policy = load_learned_policy(tmp_path / "policy.pt", env)
    td, td_dense = env.reset(), dense.reset()
    assert torch.equal(td.get(keys.OBSERVATION), td_dense.get(keys.OBSERVATION))
    assert td.get(keys.NEIGHBOURS).shape[-1] < 1000 and keys.ADJACENCY[-1] not in td["agents"].keys()
    assert torch.equal(td.get(keys.EXPERT_ACTION), td_dense.get(keys.EXPERT_ACTION))
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        for _ in range(3):
            td = step_mdp(env.step(policy(td)), keep_other=True)
    assert td.get(keys.OBSERVATION).shape == (1, 1000, 18) and td.get(keys.EXPERT_ACTION).shape == (1, 1000)
