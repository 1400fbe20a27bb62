"""swarm-rl: learned distributed coordination policies for robot swarms, on TorchRL.

The names most programs need, importable from here (each is loaded on first use, so
``import swarm_rl`` stays cheap); every one also lives in its own module:

    make_env, make_policy, register, Task, LawSpec    swarm_rl.tasks
    SwarmEnv                                           swarm_rl.envs
    RendezvousEnv, ParticleAssignmentEnv               swarm_rl.tasks.rendezvous, .particle_assignment
    GuidedNavigationEnv                                swarm_rl.tasks.guided_navigation
    evaluate, run_episodes                             swarm_rl.evaluation
    load_learned_policy, resolve_policy                swarm_rl.evaluation.policies
    ConnectivityShield                                 swarm_rl.deploy
    train (either stage), load_config                  swarm_rl.trainers, swarm_rl.trainers.config
"""

from __future__ import annotations

import importlib

_HOMES = {
    "make_env": "swarm_rl.tasks", "make_policy": "swarm_rl.tasks", "register": "swarm_rl.tasks",
    "Task": "swarm_rl.tasks", "LawSpec": "swarm_rl.tasks", "SwarmEnv": "swarm_rl.envs",
    "RendezvousEnv": "swarm_rl.tasks.rendezvous", "ParticleAssignmentEnv": "swarm_rl.tasks.particle_assignment",
    "GuidedNavigationEnv": "swarm_rl.tasks.guided_navigation",
    "evaluate": "swarm_rl.evaluation", "run_episodes": "swarm_rl.evaluation",
    "load_learned_policy": "swarm_rl.evaluation.policies", "resolve_policy": "swarm_rl.evaluation.policies",
    "ConnectivityShield": "swarm_rl.deploy",
    "train": "swarm_rl.trainers", "load_config": "swarm_rl.trainers.config",
}

__all__ = sorted(_HOMES)


def __getattr__(name: str):
    if name in _HOMES:
        value = getattr(importlib.import_module(_HOMES[name]), name)
        globals()[name] = value  # later lookups skip this function
        return value
    raise AttributeError(f"module 'swarm_rl' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *_HOMES})
