"""Resolve a policy name for ``evaluate``/``render``: a control law or a checkpoint file."""

from __future__ import annotations

from pathlib import Path

from swarm_rl.tasks import make_policy as make_law_policy, make_guard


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
GUARD_PREFIX = "guard:"


def resolve_policy(name: str, env, *, channel=None, named=None):
    """``centralized``/``circumcenter``/``averaging`` or a path to a ``.pt`` checkpoint
    (whose messages go through ``channel``; the laws send none). ``shield:NAME`` is policy
    ``NAME`` behind the connectivity shield (:mod:`swarm_rl.experts.shield`), which
    replaces every action that could break a visibility link; ``guard:NAME`` behind the
    task's guard (:mod:`swarm_rl.experts.guard`), which replaces an action where the
    agent's own view shows it wrong (a "hold" with work in sight); both: ``shield:guard:NAME`` (the shield outermost, so it
    filters the guard's actions too). ``named``: further names,
    ``{name: factory(env, channel) -> policy}`` (a trainer's ``"learned"``)."""
    for prefix in (SHIELD_PREFIX, GUARD_PREFIX):
        if name.startswith(prefix):
            inner = name[len(prefix):]
            if not inner or inner.startswith(prefix):
                raise ValueError(f"policy {name!r}: {prefix} must be followed by one policy name or file")
            if prefix == GUARD_PREFIX and inner.startswith(SHIELD_PREFIX):
                raise ValueError(f"policy {name!r}: the shield goes outside the guard, "
                                 f"{SHIELD_PREFIX}{GUARD_PREFIX}{inner[len(SHIELD_PREFIX):]}")
            policy = resolve_policy(inner, env, channel=channel, named=named)
            if prefix == SHIELD_PREFIX:
                from swarm_rl.experts.shield import ConnectivityShield

                return ConnectivityShield(policy, env)
            return make_guard(policy, env)
    if named and name in named:
        return named[name](env, channel)
    if name.endswith(".pt") or Path(name).is_file():
        return load_learned_policy(name, env, channel=channel)
    return make_law_policy(name, env)
