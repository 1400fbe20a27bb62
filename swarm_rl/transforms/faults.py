"""Fault models: agent failures (a transform), the rest as options of existing pieces.

- ``AgentFailure``: a fraction of the agents of every swarm fails at a chosen step; from
  then on they stop moving (the env freezes them), send no messages (the policy's channel
  reads ``("agents", "failed")``) and leave the goal condition (rendezvous: the diameter of
  the working agents).
- Message dropout and message noise: options of :class:`~swarm_rl.modules.MessageChannel`.
- Observation noise on the relative positions and a reduced visibility radius: options of
  :class:`~swarm_rl.transforms.NeighbourGraph`, which recomputes the graph and the counts.

:class:`Faults` gathers every level in one validated record, parsed from the CLI's
``--fault NAME=VALUE`` and applied to an environment and a policy's channel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Categorical, Composite, Unbounded
from torchrl.envs import Compose, Transform, TransformedEnv

from swarm_rl import keys
from swarm_rl.modules.channel import MessageChannel
from swarm_rl.options import parse_pairs
from swarm_rl.tasks import get_task
from swarm_rl.transforms._specs import keep_unreset
from swarm_rl.transforms.graph import NeighbourGraph

NEVER = torch.iinfo(torch.int64).max  # failure step of an agent that never fails


def failure_steps(
    shape: tuple[int, ...], *, fraction: float, at_step: int, generator: torch.Generator
) -> torch.Tensor:
    """[*B, K] int64 (``shape``): ``fraction * K`` random agents per swarm (rounded half up,
    at most ``K - 1``: one agent keeps working) fail at ``at_step``, the others never."""
    num_agents = shape[-1]
    failing = min(math.floor(fraction * num_agents + 0.5), num_agents - 1)
    rank = torch.rand(shape, generator=generator, device=generator.device).argsort(-1).argsort(-1)
    return torch.where(rank < failing, at_step, NEVER)


class AgentFailure(Transform):
    """A fraction ``f`` of the agents fails at step ``at_step`` of every episode.

    The failure steps ``("agents", "failure_step")`` are drawn before every reset and handed
    to the env with it, carried between steps and fed back to the env at every step (they are
    part of the env's state spec); ``("agents", "failed")`` says who has failed by now. The
    package's envs stop a failed agent at once and leave it out of the goal and the expert's
    plan. On any other env the transform replaces a failed agent's action (an inverse
    transform): integer actions by ``hold_action``, continuous ones by zeros. In a
    ``Compose`` with an action transform such as ``WaypointController``, put
    ``AgentFailure`` after it, so that it sees the discrete action first.

    Keyword Args:
        fraction: ``f`` in ``[0, 1)``; ``f K`` agents per swarm fail (rounded half up).
        at_step: the step at which they fail (0: from the start).
        seed: seed of the draw of which agents fail. Copies of the transform (one per
            worker of a ``SerialEnv``/``ParallelEnv``) draw alike unless given distinct seeds.
        action_key: the per-agent action replaced for failed agents.
        hold_action: the integer action of a failed agent (0 is "hold" in this package).
    """

    def __init__(self, *, fraction: float, at_step: int = 0, seed: int = 0, action_key=keys.ACTION,
                 hold_action: int = 0):
        if not (isinstance(fraction, (int, float)) and 0.0 <= fraction < 1.0):
            raise ValueError(f"fraction must lie in [0, 1), got {fraction!r}")
        if not isinstance(at_step, int) or at_step < 0:
            raise ValueError(f"at_step must be an integer >= 0, got {at_step!r}")
        super().__init__(in_keys=[keys.STEP_COUNT], out_keys=[keys.FAILURE_STEP, keys.FAILED],
                         in_keys_inv=[action_key], out_keys_inv=[action_key])
        self.fraction, self.at_step, self.hold_action = float(fraction), at_step, int(hold_action)
        self.generator = torch.Generator(device="cpu").manual_seed(int(seed))  # CPU draws: alike on every device

    def _failed(self, tensordict: TensorDictBase, failure_step: torch.Tensor) -> TensorDictBase:
        tensordict.set(keys.FAILURE_STEP, failure_step)
        tensordict.set(keys.FAILED, tensordict.get(keys.STEP_COUNT) >= failure_step)
        return tensordict

    def _reset_env_preprocess(self, tensordict: TensorDictBase | None) -> TensorDictBase:
        shape = (*self.parent.batch_size, self.parent.full_observation_spec[keys.AGENTS].shape[-1])
        if tensordict is None:
            tensordict = TensorDict(batch_size=self.parent.batch_size, device=self.parent.device)
        fresh = failure_steps(shape, fraction=self.fraction, at_step=self.at_step,
                              generator=self.generator).to(tensordict.device)
        tensordict.set(keys.FAILURE_STEP, keep_unreset(fresh, tensordict.get(keys.FAILURE_STEP, None),
                                                      tensordict.get(keys.RESET, None)))
        return tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._failed(tensordict_reset, tensordict.get(keys.FAILURE_STEP))

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._failed(next_tensordict, tensordict.get(keys.FAILURE_STEP))

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        failed, key = tensordict.get(keys.FAILED, None), self.in_keys_inv[0]
        action = tensordict.get(key, None)
        if failed is None or action is None or not failed.any():
            return tensordict
        mask = failed.reshape(*failed.shape, *([1] * (action.ndim - failed.ndim)))
        held = 0.0 if action.is_floating_point() else self.hold_action
        tensordict.set(key, torch.where(mask, torch.as_tensor(held, dtype=action.dtype, device=action.device), action))
        return tensordict

    def _specs(self, spec: Composite, k: int) -> None:
        shape = (*spec.shape, k)
        spec[keys.FAILURE_STEP] = Unbounded(shape=shape, dtype=torch.int64, device=spec.device)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        k = observation_spec[keys.AGENTS].shape[-1]
        self._specs(observation_spec, k)
        observation_spec[keys.FAILED] = Categorical(
            2, shape=(*observation_spec.shape, k), dtype=torch.bool, device=observation_spec.device
        )
        return observation_spec

    def transform_input_spec(self, input_spec: Composite) -> Composite:
        state = input_spec["full_state_spec"]
        k = self.parent.full_observation_spec[keys.AGENTS].shape[-1] if self.parent is not None else None
        if k is None:
            raise RuntimeError("AgentFailure must be attached to an env")
        if keys.AGENTS not in state.keys():
            state[keys.AGENTS] = Composite(shape=(*state.shape, k), device=state.device)
        self._specs(state, k)
        return input_spec

    def __repr__(self) -> str:
        return f"{type(self).__name__}(fraction={self.fraction}, at_step={self.at_step})"


@dataclass(frozen=True)
class Faults:
    """Every fault level of one evaluation; all zero (the default) is the perfect swarm."""

    message_dropout: float = 0.0  # probability that one message j -> i is lost at one step
    message_noise: float = 0.0  # std of the Gaussian noise on each delivered message component
    agent_failure: float = 0.0  # fraction of the agents of each swarm that fail
    failure_step: int = 0  # step at which they fail
    observation_noise: float = 0.0  # std of the noise on each measured relative position
    visibility: float = 0.0  # visibility radius below the env's d_lim; 0: d_lim

    def __post_init__(self):
        for name in ("message_dropout", "agent_failure"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0.0 <= value <= 1.0):
                raise ValueError(f"fault {name} must lie in [0, 1], got {value!r}")
        if self.agent_failure >= 1.0:
            raise ValueError(f"fault agent_failure must be below 1 (one agent keeps working), got {self.agent_failure}")
        for name in ("message_noise", "observation_noise", "visibility"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and value >= 0.0):
                raise ValueError(f"fault {name} must be a number >= 0, got {value!r}")
        if not isinstance(self.failure_step, int) or self.failure_step < 0:
            raise ValueError(f"fault failure_step must be an integer >= 0, got {self.failure_step!r}")
        if self.failure_step and not self.agent_failure:
            raise ValueError("fault failure_step needs agent_failure > 0")

    @classmethod
    def parse(cls, pairs: list[str]) -> Faults:
        """``["message_dropout=0.2", "agent_failure=0.1"]`` -> ``Faults``; unknown names rejected."""
        names = {f.name for f in fields(cls)}
        values = parse_pairs(pairs, allowed=names, flag="--fault", what="fault", numbers_only=True)
        return cls(**values)

    @property
    def any(self) -> bool:
        return any(getattr(self, f.name) for f in fields(self) if f.name != "failure_step")

    def channel(self, *, seed: int = 0) -> MessageChannel | None:
        """The message channel of a learned policy under these faults (``None``: perfect).
        Each fault draws from its own generator (seeds ``seed``, ``seed + 1``, ``seed + 2``)."""
        if not (self.message_dropout or self.message_noise):
            return None
        return MessageChannel(dropout=self.message_dropout, noise=self.message_noise, seed=seed + 2)

    def transforms(self, env, *, seed: int = 0) -> list[Transform]:
        """The env-side transforms of these faults for one of the package's envs."""
        out: list[Transform] = []
        supported = get_task(env.task).env_faults
        if self.agent_failure:
            if "agent_failure" not in supported:
                raise ValueError(f"fault agent_failure is not defined for the {env.task} task")
            out.append(AgentFailure(fraction=self.agent_failure, at_step=self.failure_step, seed=seed))
        if self.observation_noise or self.visibility:
            for name in ("observation_noise", "visibility"):
                if getattr(self, name) and name not in supported:
                    raise ValueError(f"fault {name} acts on the agent-to-agent view, which is not the whole "
                                     f"{env.task} observation")
            radius = self.visibility or env.d_lim
            if not env.r_in < radius <= env.d_lim:
                raise ValueError(f"fault visibility must lie in (r_in, d_lim] = ({env.r_in}, {env.d_lim}], got {radius}")
            if env.sparse and self.observation_noise:
                raise ValueError("fault observation_noise needs the dense layout: --env neighbours=dense")
            out.append(NeighbourGraph(geometry=replace(env.geometry, d_lim=radius), noise=self.observation_noise,
                                      seed=seed + 1, neighbours="sparse" if env.sparse else "dense",
                                      blocks=tuple(getattr(env, "observe", ())), block_d_lim=env.d_lim))
        return out

    def apply(self, env, *, seed: int = 0):
        """``env`` with the env-side faults (itself when there are none)."""
        transforms = self.transforms(env, seed=seed)
        return TransformedEnv(env, Compose(*transforms)) if transforms else env
