"""A fourth task built from docs/tasks.md's steps only, run through DAgger and evaluate.

"homing": K agents must all come within eps of a home point that every agent sees in its
own bins. Steps 1-4 of the guide, in the guide's order; the test then trains and evaluates.
"""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from swarm_rl import keys
from swarm_rl.cli import main
from swarm_rl.core.geometry import nearest_action, radial_bins, visible_bins
from swarm_rl.envs import SwarmEnv
from swarm_rl.envs.starts import sample_disc
from swarm_rl.evaluation import evaluate
from swarm_rl.reproduce import Settings, reproduce
from swarm_rl.tasks import LawSpec, Task, get_task, register, task_names, unregister
from swarm_rl.trainers import train
from swarm_rl.trainers.config import load_config


# Step 1: the law(s), pure functions of tensors.
def homing_law(positions: torch.Tensor, centres: torch.Tensor) -> torch.Tensor:
    """Every agent heads for the origin: positions [*B, K, 2], centres [P, 2] -> [*B, K]."""
    return nearest_action(-positions, centres)


# Step 2: the environment, a SwarmEnv with its hooks.
class HomingEnv(SwarmEnv):
    task = "homing"

    def __init__(self, *, num_agents: int, eps: float = 0.5, **kwargs):
        self.eps = eps
        super().__init__(num_agents=num_agents, **kwargs)

    def _observation_dim(self) -> int:
        return 2 * self.num_bins  # neighbour counts, then the home's bin

    def _sample_states(self, n: int) -> TensorDict:
        home_gap = torch.tensor([2.0 * self.swarm_radius, 0.0])
        positions = sample_disc((n, self.num_agents), self.swarm_radius, self.rng, self.rng.device) + home_gap
        return TensorDict({"positions": positions, "velocities": torch.zeros_like(positions)}, [n],
                          device=self.device)

    def _acceptable(self, state, obs) -> torch.Tensor:
        return self._connected(obs) & ~obs["goal"]

    def _observe(self, state, failed=None) -> dict:
        positions = state["positions"]
        view = visible_bins(positions, **self.geometry.as_dict())
        home = radial_bins(-positions, r_in=self.r_in, num_sectors=self.num_sectors)
        home = torch.nn.functional.one_hot(home, self.num_bins).float()
        return {"observation": torch.cat([view.counts, home], -1), "adjacency": view.visible,
                "neighbour_bins": view.bins, "goal": (positions.norm(dim=-1) <= self.eps).all(-1)}

    def _expert(self, state, failed=None) -> torch.Tensor:
        return homing_law(state["positions"], self.action_centres)


# Step 3: the task record.
HOMING = Task(name="homing", env=HomingEnv, expert=LawSpec(homing_law, (keys.POSITIONS,)),
              observation_blocks=("agents", "home"), time_name="t_H", agents=(4, 6))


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
                       "loss.segment_length=3", "model.hidden=[16]", "comm_size=2", "train.iterations=3",
                       "eval.interval=0", "eval.final_agents=[4]", "eval.final_trials=3", "eval.workers=1",
                       "logger.backend=none", f"logger.out_dir={tmp_path}"])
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
