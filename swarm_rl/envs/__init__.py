"""Batched TorchRL environments: the shared swarm machinery and the paper's two tasks.

Build one by task name with :func:`swarm_rl.tasks.make_env` (the registry of tasks).
"""

from swarm_rl.envs._base import SwarmEnv
from swarm_rl.envs.particle_assignment import ParticleAssignmentEnv
from swarm_rl.envs.rendezvous import RendezvousEnv
from swarm_rl.envs.starts import START_FAMILIES, START_OPTIONS

__all__ = ["SwarmEnv", "RendezvousEnv", "ParticleAssignmentEnv", "START_FAMILIES", "START_OPTIONS"]
