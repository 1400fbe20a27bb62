"""The registry of tasks, and what is built from a task's name: its env and its policies.

The package's tasks register themselves on import (:mod:`swarm_rl.tasks`); another package
adds one with :func:`register`, or by an entry point in the group ``swarm_rl.tasks`` whose
object is a :class:`~swarm_rl.tasks.base.Task` (loaded the first time a name is looked up),
after which every command accepts it. Worker processes (``--workers``, ``collector.workers``)
start fresh interpreters: they see the package's tasks and the entry points, not a task
registered at run time in the parent.
"""

from __future__ import annotations

import inspect
from functools import partial
from importlib.metadata import entry_points

from swarm_rl import keys
from swarm_rl.envs import SwarmEnv
from swarm_rl.deploy.guard import Guard
from swarm_rl.experts.policies import HOLD, LawPolicy, hold_policy
from swarm_rl.tasks.base import LawSpec, Task

ENTRY_POINT_GROUP = "swarm_rl.tasks"
_TASKS: dict[str, Task] = {}
_plugins_loaded = False


def register(task: Task, *, replace: bool = False) -> Task:
    """Add ``task`` to the registry (``replace``: over one of the same name)."""
    if not isinstance(task, Task):
        raise TypeError(f"register() takes a Task, got {type(task).__name__}")
    if task.name in _TASKS and not replace and _TASKS[task.name] is not task:
        raise ValueError(f"a task named {task.name!r} is already registered")
    _TASKS[task.name] = task
    return task


def unregister(name: str) -> None:
    """Remove a registered task (a test's, say); a ValueError lists the registered ones."""
    get_task(name)
    del _TASKS[name]


def _load_plugins() -> None:
    """Register every entry point's task once; a broken one (or one that takes a registered
    name) is a ValueError naming it, after the others have loaded."""
    global _plugins_loaded
    if _plugins_loaded:
        return
    _plugins_loaded = True
    errors = []
    for point in entry_points(group=ENTRY_POINT_GROUP):
        try:
            task = point.load()
            if not isinstance(task, Task):
                raise ValueError(f"it is a {type(task).__name__}, not a swarm_rl.tasks.Task")
            register(task)
        except Exception as error:
            errors.append(f"task entry point {point.name!r} ({point.value}): {error}")
    if errors:
        raise ValueError("; ".join(errors))


def task_names() -> list[str]:
    """Every registered task's name, in registration order."""
    _load_plugins()
    return list(_TASKS)


def get_task(name: str) -> Task:
    """The registered task of that name; a ValueError lists the valid ones."""
    if name not in _TASKS:
        _load_plugins()
    if name not in _TASKS:
        raise ValueError(f"task must be one of {', '.join(_TASKS)}, got {name!r}")
    return _TASKS[name]


def make_env(task: str, **kwargs) -> SwarmEnv:
    """Build the environment of a registered task by name."""
    return get_task(task).env(**kwargs)


def option_names(task: str) -> set[str]:
    """Every keyword argument the task's environment takes (its own and :class:`SwarmEnv`'s)."""
    names = set()
    for cls in get_task(task).env.__mro__:
        if issubclass(cls, SwarmEnv):
            names |= set(inspect.signature(cls.__init__).parameters)
    return names - {"self", "kwargs"}


def make_policy(name: str, env) -> LawPolicy:
    """The named control law of ``env``'s task (``env.task``), acting with its action
    centres; the laws read the graph where the env emits it (``env.graph_key``: the neighbour
    lists instead of the adjacency on the sparse layout). Every task also has ``hold``
    (:func:`~swarm_rl.experts.policies.hold_policy`), the control for its wrappers."""
    available = get_task(env.task).policies
    if name == HOLD:
        return hold_policy(env.action_centres)
    if name not in available:
        raise ValueError(f"unknown policy {name!r} for task {env.task!r}; available: {', '.join([*available, HOLD])}")
    spec = available[name]
    return LawPolicy(spec.bind(env.geometry, env.gains), _graph_keys(spec, env), centres=env.action_centres,
                     name=name, optional_keys=spec.optional_keys)


def guard_law(task: str) -> LawSpec:
    """The guard law of a registered task (:mod:`swarm_rl.deploy.guard`); a ValueError
    naming the tasks that have one for a task without."""
    spec = get_task(task).guard
    if spec is None:
        with_law = [name for name in task_names() if get_task(name).guard is not None]
        raise ValueError(f"the {task} task has no guard law (guard:); tasks with one: {', '.join(with_law)}")
    return spec


def make_guard(policy, env, *, channel=None) -> Guard:
    """``policy`` behind the guard of ``env``'s task (:func:`guard_law`); a law that passes
    messages (``LawSpec.messages``) sends them through ``channel`` (``None``: perfect)."""
    spec = guard_law(env.task)
    law = partial(spec.bind(env.geometry, env.gains), eps=env.eps,
                  **({"channel": channel} if spec.messages else {}))
    return Guard(policy, law, _graph_keys(spec, env), centres=env.action_centres, optional_keys=spec.optional_keys)


def _graph_keys(spec, env) -> tuple:
    """A law's in-keys on ``env``: its graph (:attr:`~swarm_rl.envs.SwarmEnv.graph_key`) for
    the adjacency."""
    return tuple(env.graph_key if key == keys.ADJACENCY else key for key in spec.in_keys)
