"""Tasks as plugins: one :class:`Task` record per task, one registry.

The package's three tasks register here; :func:`register` (or an entry point in the group
``swarm_rl.tasks``) adds another, which every command then accepts (``docs/tasks.md``).
"""

from swarm_rl.tasks import guided_navigation, particle_assignment, rendezvous
from swarm_rl.tasks.base import ENV_FAULTS, LawSpec, Task
from swarm_rl.tasks.guided_navigation import GuidedNavigationEnv
from swarm_rl.tasks.particle_assignment import ParticleAssignmentEnv
from swarm_rl.tasks.rendezvous import RendezvousEnv
from swarm_rl.tasks.registry import (
    get_task, guard_law, make_env, make_guard, make_policy, option_names, register, task_names, unregister,
)

for _module in (rendezvous, particle_assignment, guided_navigation):
    register(_module.TASK)

__all__ = ["Task", "LawSpec", "ENV_FAULTS", "RendezvousEnv", "ParticleAssignmentEnv", "GuidedNavigationEnv", "register", "get_task", "task_names",
           "make_env", "make_policy", "make_guard", "guard_law", "option_names",
           "unregister"]
