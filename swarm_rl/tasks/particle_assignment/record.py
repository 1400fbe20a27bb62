"""Particle assignment (paper section 5.2): the bottleneck-assignment expert."""

from __future__ import annotations

from swarm_rl import keys
from swarm_rl.tasks.base import CONFIG_DIR, LawSpec, Task
from swarm_rl.tasks.particle_assignment.env import ParticleAssignmentEnv
from swarm_rl.tasks.particle_assignment.guard import assignment_guard
from swarm_rl.tasks.particle_assignment.laws import EXPERT


def overlay(ax, frame, env) -> str:
    """Covered targets filled green, uncovered ones hollow red."""
    targets = frame[keys.TARGETS][0]
    gap = (targets.unsqueeze(0) - frame[keys.POSITIONS][0].unsqueeze(1)).norm(dim=-1)
    covered = (gap < env.eps).any(0).cpu().numpy()
    t = targets.cpu().numpy()
    ax.scatter(t[covered, 0], t[covered, 1], marker="D", s=30, c="tab:green", label="covered")
    ax.scatter(t[~covered, 0], t[~covered, 1], marker="D", s=30, facecolors="none",
               edgecolors="tab:red", label="uncovered")
    return f"covered {int(covered.sum())}/{len(t)}"


TASK = Task(
    name="particle_assignment",
    env=ParticleAssignmentEnv,
    expert=EXPERT,
    guard=LawSpec(assignment_guard, (keys.POSITIONS, keys.TARGETS, keys.ADJACENCY), params=("d_lim",),
                  messages=True),
    observation_blocks=("agents", "covered_targets", "uncovered_targets"),
    time_name="t_PA",
    agents=(2, 5, 10, 20),
    critic_points=("positions", "targets"),
    landmarks=(keys.TARGETS,),
    overlay=overlay,
    config=CONFIG_DIR / "particle_assignment.yaml",
    finetune_config=CONFIG_DIR / "finetune_particle_assignment.yaml",
    summary="K agents cover K targets (each within eps of an agent); expert: the bottleneck assignment",
)
