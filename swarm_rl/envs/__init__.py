"""Batched TorchRL environments of the paper's two tasks."""

import inspect

from swarm_rl.envs._base import SwarmEnv
from swarm_rl.envs.particle_assignment import ParticleAssignmentEnv
from swarm_rl.envs.rendezvous import RendezvousEnv
from swarm_rl.envs.starts import START_FAMILIES, START_OPTIONS

TASKS = {"rendezvous": RendezvousEnv, "particle_assignment": ParticleAssignmentEnv}


def make_env(task: str, **kwargs) -> SwarmEnv:
    """Build the environment of a task by name (``rendezvous`` or ``particle_assignment``)."""
    if task not in TASKS:
        raise ValueError(f"task must be one of {sorted(TASKS)}, got {task!r}")
    return TASKS[task](**kwargs)


def option_names(task: str) -> set[str]:
    """Every keyword argument the task's environment takes (its own and :class:`SwarmEnv`'s)."""
    if task not in TASKS:
        raise ValueError(f"task must be one of {sorted(TASKS)}, got {task!r}")
    names = set(inspect.signature(TASKS[task].__init__).parameters)
    names |= set(inspect.signature(SwarmEnv.__init__).parameters)
    return names - {"self", "kwargs"}


__all__ = ["SwarmEnv", "RendezvousEnv", "ParticleAssignmentEnv", "TASKS", "START_FAMILIES", "START_OPTIONS",
           "make_env", "option_names"]
