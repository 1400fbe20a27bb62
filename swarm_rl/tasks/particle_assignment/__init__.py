"""Particle assignment (paper section 5.2), in one home: the env, the bottleneck-assignment
expert (cold and warm-started), the guard law and the task record."""

from swarm_rl.tasks.particle_assignment.env import ParticleAssignmentEnv
from swarm_rl.tasks.particle_assignment.guard import assignment_guard
from swarm_rl.tasks.particle_assignment.laws import EXPERT, assignment_expert, warm_assignment_expert
from swarm_rl.tasks.particle_assignment.record import TASK

__all__ = ["ParticleAssignmentEnv", "TASK", "EXPERT", "assignment_expert", "warm_assignment_expert",
           "assignment_guard"]
