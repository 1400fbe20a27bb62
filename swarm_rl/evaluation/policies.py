"""Resolve a policy name for ``evaluate``/``render``: a control law or a checkpoint file."""

from __future__ import annotations

from pathlib import Path

from swarm_rl.experts import make_policy as make_law_policy


def load_learned_policy(path: str | Path, env, *, comm_size: int | None = None):
    """A checkpoint's policy for ``env``; a ValueError names any task, bin-count,
    observation or (when given) message-size mismatch."""
    from swarm_rl.modules.policy import make_actor
    from swarm_rl.trainers.checkpoint import build_net, check_compatible, load

    payload = load(path)
    check_compatible(payload, task=env.task, num_bins=env.num_bins, obs_dim=env.observation_dim,
                     comm_size=comm_size)
    return make_actor(build_net(payload))


def resolve_policy(name: str, env):
    """``centralized``/``circumcenter``/``averaging`` or a path to a ``.pt`` checkpoint."""
    if name.endswith(".pt") or Path(name).is_file():
        return load_learned_policy(name, env)
    return make_law_policy(name, env)
