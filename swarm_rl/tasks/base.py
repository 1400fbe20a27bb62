"""A task as one record: its environment and everything the pipeline asks of it.

A :class:`Task` names the :class:`~swarm_rl.envs.SwarmEnv` subclass that simulates it
(state sampling and start families, goal, observation, rewards, the expert's labels) and
declares what the layers above need without testing the task's name: the expert and the
baselines as control laws (:class:`LawSpec`), the names of the observation blocks (export
metadata), the name of the goal time, which faults and training starts it supports, what
a centralized critic reads, how a frame is drawn, its guard law (what the
guard corrects a policy with) and its default configs.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from functools import partial
from pathlib import Path

from swarm_rl.core.records import BinGeometry, Gains


CONFIG_DIR = Path(__file__).resolve().parents[1] / "configs"
ENV_FAULTS = ("agent_failure", "observation_noise", "visibility")  # the faults that act on the env


@dataclass(frozen=True)
class LawSpec:
    """A control law and what it reads.

    The policy calls ``law(*[td[key] for key in in_keys], centres, **optional, **params)``:
    ``in_keys`` are what the law may read (a distributed law reads positions only through
    the graph, :data:`~swarm_rl.keys.ADJACENCY`, replaced by the neighbour lists on the sparse
    layout); ``optional_keys`` maps keyword arguments to keys passed only when present
    (faults); ``params`` names constants of the env (``d_lim``, ``dt``, ``kp``, ...) bound
    once when the policy is built. ``messages``: a guard law that passes messages between
    neighbours takes ``channel=`` (the policy's :class:`~swarm_rl.modules.channel.MessageChannel`),
    so the message faults of an evaluation reach it too.
    """

    law: Callable
    in_keys: tuple
    optional_keys: Mapping[str, tuple] = field(default_factory=dict)
    params: tuple[str, ...] = ()
    messages: bool = False

    def __post_init__(self):
        known = [f.name for f in fields(BinGeometry)] + [f.name for f in fields(Gains)]
        unknown = [name for name in self.params if name not in known]
        if unknown:
            raise ValueError(f"LawSpec params {unknown} are not fields of BinGeometry or Gains ({', '.join(known)})")

    def bind(self, geometry: BinGeometry, gains: Gains) -> Callable:
        """The law with its ``params`` bound from the two records."""
        if not self.params:
            return self.law
        constants = {**geometry.as_dict(), **gains.as_dict()}
        return partial(self.law, **{name: constants[name] for name in self.params})


def _no_overlay(ax, frame, env) -> str:
    return ""


@dataclass(frozen=True)
class Task:
    """Everything task-specific, in one place (see the module docstring).

    Args:
        name: the registry name (``swarm-rl tasks``), equal to ``env.task``.
        env: the environment class.
        expert: the centralized expert (policy name ``"centralized"``, the training labels).
        baselines: further named control laws (distributed baselines).
        guard: the guard law (:mod:`swarm_rl.deploy.guard`): ``law(*in_keys, centres,
            action=..., eps=env.eps, **params)`` -> [*B, K], the policy's ``action`` except
            where the agent's own view shows it wrong; ``None``: the task has no guard
            (``guard:NAME`` is refused).
        observation_blocks: names of the ``P``-wide blocks of an agent's observation.
        time_name: the goal time's symbol in tables and plots (``t_RV``).
        agents: the swarm sizes ``swarm-rl evaluate`` uses by default.
        env_faults: the env-side faults defined for it (:data:`ENV_FAULTS`; message faults
            work on every task).
        starts: the env takes the start families and patches (options ``start``, ``patch_of``).
        critic_points: state entries that are positions (a centralized critic reads them
            relative to the swarm's centroid; every other state entry as it is).
        swarm_state: state entries of the whole swarm rather than one per agent (a goal).
        landmarks: state entries of fixed points drawn with the agents (targets, a goal).
        overlay: ``(ax, frame, env) -> title``: the task's marks on a matplotlib axis for
            env 0 of a recorded frame (:mod:`swarm_rl.evaluation.render`).
        config, finetune_config: default training configs (YAML) of DAgger and PPO.
        summary: one line for ``swarm-rl tasks --long``.
    """

    name: str
    env: type
    expert: LawSpec
    baselines: Mapping[str, LawSpec] = field(default_factory=dict)
    guard: LawSpec | None = None
    observation_blocks: tuple[str, ...] = ("agents",)
    time_name: str = "t"
    agents: tuple[int, ...] = (10, 20, 50, 100)
    env_faults: frozenset[str] = frozenset()
    starts: bool = False
    critic_points: tuple[str, ...] = ("positions",)
    swarm_state: tuple[str, ...] = ()
    landmarks: tuple[tuple, ...] = ()
    overlay: Callable = _no_overlay
    config: Path | None = None
    finetune_config: Path | None = None
    summary: str = ""

    def __post_init__(self):
        if getattr(self.env, "task", None) != self.name:
            raise ValueError(f"task {self.name!r}: its env class {self.env.__name__} has task = "
                             f"{getattr(self.env, 'task', None)!r}")
        if "centralized" in self.baselines:
            raise ValueError(f"task {self.name!r}: 'centralized' is the expert's name, not a baseline's")
        if ("agent_failure" in self.env_faults) != bool(getattr(self.env, "supports_failures", False)):
            raise ValueError(f"task {self.name!r}: env_faults has agent_failure exactly when "
                             f"{self.env.__name__}.supports_failures is true")
        unknown = set(self.env_faults) - set(ENV_FAULTS)
        if unknown:
            raise ValueError(f"task {self.name!r}: unknown env_faults {sorted(unknown)}; known: {', '.join(ENV_FAULTS)}")

    @property
    def policies(self) -> dict[str, LawSpec]:
        """Every control law by policy name, the expert first."""
        return {"centralized": self.expert, **self.baselines}

    def config_path(self, stage: str = "imitation") -> Path | None:
        """The default training config of ``stage`` (``imitation`` or ``finetune``); ``None``:
        the config's own defaults (:class:`~swarm_rl.trainers.fields.TrainConfig`)."""
        path = self.config if stage == "imitation" else self.finetune_config
        return None if path is None else Path(path)
