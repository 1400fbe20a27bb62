"""The shared swarm machinery: :class:`SwarmEnv` (batching, partial resets, dynamics, the
graph layouts, observation blocks) and the start families. The task envs live in their
homes under :mod:`swarm_rl.tasks`; build one by name with :func:`swarm_rl.tasks.make_env`.
"""

from swarm_rl.envs._base import SwarmEnv
from swarm_rl.envs.layout import AgentsView
from swarm_rl.envs.starts import START_FAMILIES, START_OPTIONS

__all__ = ["SwarmEnv", "AgentsView", "START_FAMILIES", "START_OPTIONS"]
