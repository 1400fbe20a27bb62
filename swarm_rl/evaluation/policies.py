"""Resolve a policy name for ``evaluate``/``render``: a control law or a checkpoint file."""

from __future__ import annotations

from pathlib import Path

from swarm_rl.tasks import make_policy as make_law_policy


def load_learned_policy(path: str | Path, env, *, comm_size: int | None = None, channel=None):
    """A checkpoint's policy for ``env``, on the env's device; a ValueError names any task,
    bin-count, observation or (when given) message-size mismatch. ``channel``: a
    :class:`~swarm_rl.modules.MessageChannel` with faults (default: perfect)."""
    from swarm_rl.modules.policy import make_actor
    from swarm_rl.io.checkpoint import POLICY_FIELDS, build_net, check_compatible, load

    payload = load(path, require=POLICY_FIELDS)
    check_compatible(payload, task=env.task, num_bins=env.num_bins, obs_dim=env.observation_dim,
                     comm_size=comm_size, geometry=env.geometry)
    return make_actor(build_net(payload).to(env.device), channel=channel)


SHIELD_PREFIX = "shield:"


def resolve_policy(name: str, env, *, channel=None, named=None):
    """``centralized``/``circumcenter``/``averaging`` or a path to a ``.pt`` checkpoint
    (whose messages go through ``channel``; the laws send none). ``shield:NAME`` is policy
    ``NAME`` behind the connectivity shield (:mod:`swarm_rl.experts.shield`), which
    replaces every action that could break a visibility link. ``named``: further names,
    ``{name: factory(env, channel) -> policy}`` (a trainer's ``"learned"``)."""
    if name.startswith(SHIELD_PREFIX):
        from swarm_rl.experts.shield import ConnectivityShield

        inner = name[len(SHIELD_PREFIX):]
        if not inner or inner.startswith(SHIELD_PREFIX):
            raise ValueError(f"policy {name!r}: {SHIELD_PREFIX} must be followed by one policy name or file")
        return ConnectivityShield(resolve_policy(inner, env, channel=channel, named=named), env)
    if named and name in named:
        return named[name](env, channel)
    if name.endswith(".pt") or Path(name).is_file():
        return load_learned_policy(name, env, channel=channel)
    return make_law_policy(name, env)
