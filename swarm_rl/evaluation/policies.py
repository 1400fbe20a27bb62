"""Resolve a policy name for ``evaluate``/``render``: a control law or a checkpoint file."""

from __future__ import annotations

from pathlib import Path

from swarm_rl.tasks import guard_law, make_guard
from swarm_rl.tasks import make_policy as make_law_policy


def load_learned_policy(path: str | Path, env, *, comm_size: int | None = None, channel=None):
    """A checkpoint's policy for ``env``, on the env's device; a ValueError names any task,
    bin-count, observation or (when given) message-size mismatch. ``channel``: a
    :class:`~swarm_rl.modules.MessageChannel` with faults (default: perfect)."""
    from swarm_rl.modules.policy import make_actor
    from swarm_rl.io.checkpoint import POLICY_FIELDS, build_net, check_compatible, load, observed_blocks

    payload = load(path, require=POLICY_FIELDS)
    blocks, present = observed_blocks(payload), list(getattr(env, "observe", ()))
    if blocks != present and payload["task"] == env.task:
        raise ValueError(f"checkpoint {str(path)!r} reads the observation blocks {blocks}, the env gives {present}: "
                         f"make the env with observe={blocks}")
    check_compatible(payload, task=env.task, num_bins=env.num_bins, obs_dim=env.observation_dim,
                     comm_size=comm_size, geometry=env.geometry)
    return make_actor(build_net(payload).to(env.device), channel=channel)


SHIELD_PREFIX = "shield:"
GUARD_PREFIX = "guard:"


def resolve_policy(name: str, env, *, channel=None, named=None):
    """A task's law (``centralized``, ``circumcenter``, ..., ``hold``) or a path to a ``.pt`` checkpoint
    (whose messages go through ``channel``; the laws send none). ``shield:NAME`` is policy
    ``NAME`` behind the connectivity shield (:mod:`swarm_rl.deploy.shield`), which
    replaces every action that could break a visibility link; ``guard:NAME`` behind the
    task's guard (:mod:`swarm_rl.deploy.guard`), which replaces an action where the
    agent's own view shows it wrong (a "hold" with work in sight; a guard that relays
    messages sends them through ``channel`` too); both: ``shield:guard:NAME``
    (the shield outermost, so it filters the guard's actions too). ``named``: further names,
    ``{name: factory(env, channel) -> policy}`` (a trainer's ``"learned"``)."""
    shield, guard, inner = _wrappers(name)
    if guard:
        try:
            guard_law(env.task)  # before a checkpoint is read
        except ValueError as error:
            raise ValueError(f"policy {name!r}: {error}") from None
    if named and inner in named:
        policy = named[inner](env, channel)
    elif inner.endswith(".pt") or Path(inner).is_file():
        policy = load_learned_policy(inner, env, channel=channel)
    else:
        policy = make_law_policy(inner, env)
    if guard:
        policy = make_guard(policy, env, channel=channel)  # its messages through the policy's channel
    if shield:
        from swarm_rl.deploy.shield import ConnectivityShield

        policy = ConnectivityShield(policy, env)
    return policy


def policy_observation(names, env_kwargs: dict | None = None) -> dict:
    """The env arguments the checkpoints among ``names`` need to read their observation
    (``{"observe": [...]}``, or ``{}`` for the task's own), given the ``env_kwargs`` a user
    passed; a ValueError when two checkpoints, or a checkpoint and ``env_kwargs``, ask for
    different blocks (evaluate them in separate runs)."""
    from swarm_rl.io.checkpoint import POLICY_FIELDS, load, observed_blocks

    wanted: dict[str, str] = {}
    for name in names:
        inner = _wrappers(name)[2]
        if inner.endswith(".pt") or Path(inner).is_file():
            wanted.setdefault(tuple(observed_blocks(load(inner, require=POLICY_FIELDS))), inner)
    given = (env_kwargs or {}).get("observe")
    if given is not None:
        from swarm_rl.envs.checks import block_names

        wanted.setdefault(block_names(given), "the env's observe")
    if len(wanted) > 1:
        detail = "; ".join(f"{source}: {', '.join(blocks) or 'no further blocks'}" for blocks, source in wanted.items())
        raise ValueError(f"the policies read different observations ({detail}); evaluate them in separate runs")
    blocks = next(iter(wanted), ())
    return {"observe": list(blocks)} if blocks else {}


def _wrappers(name: str) -> tuple[bool, bool, str]:
    """``[shield:][guard:]NAME`` -> (shield, guard, NAME); a ValueError naming ``name`` for
    anything else that starts with a prefix."""
    shield = name.startswith(SHIELD_PREFIX)
    rest = name[len(SHIELD_PREFIX):] if shield else name
    guard = rest.startswith(GUARD_PREFIX)
    rest = rest[len(GUARD_PREFIX):] if guard else rest
    if not rest or rest.startswith((SHIELD_PREFIX, GUARD_PREFIX)):
        order = f"{SHIELD_PREFIX}{GUARD_PREFIX}"
        raise ValueError(f"policy {name!r}: write [{SHIELD_PREFIX}][{GUARD_PREFIX}]NAME, each at most once and "
                         f"in that order ({order}NAME: the shield outside the guard), followed by one policy "
                         f"name or file")
    return shield, guard, rest
