"""``WaypointController``: the package's discrete waypoint actions for envs driven by forces.

A policy of this package picks, per agent, one of ``P`` action centres (hold, or the centre
of a ring sector). This transform turns that choice into the force the PD controller of the
package's environments would apply, ``u = clip(kp (w - s) - kd v, u_max)`` with ``w - s``
the action centre, so a continuous-force simulator (VMAS, for example) integrates the same
motion. The env's action spec becomes ``Categorical(P)`` per agent.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Categorical, Composite
from torchrl.envs import Transform

from swarm_rl import keys
from swarm_rl.core.dynamics import clip_norm, pd_control
from swarm_rl.core.records import BinGeometry, Gains
from swarm_rl.transforms._specs import keep_unreset


class WaypointController(Transform):
    """Discrete action centres in, PD forces out (an inverse transform on the action).

    Keyword Args:
        geometry: the bins' geometry, which fixes the action centres
            (:class:`~swarm_rl.core.records.BinGeometry`; default the package's).
        gains: the PD gains and force limit (:class:`~swarm_rl.core.records.Gains`; its
            ``dt`` is the simulator's business).
        action_key: the action entry, discrete outside and a force [*B, K, 2] inside.
        velocities_key: per-agent velocities [*B, K, 2] in the env's observation.
    """

    def __init__(
        self,
        *,
        geometry: BinGeometry = BinGeometry(),
        gains: Gains = Gains(),
        action_key=keys.ACTION,
        velocities_key=keys.VELOCITIES,
    ):
        if not isinstance(geometry, BinGeometry):
            raise ValueError(f"geometry must be a BinGeometry, got {type(geometry).__name__}")
        if not isinstance(gains, Gains):
            raise ValueError(f"gains must be a Gains, got {type(gains).__name__}")
        super().__init__(in_keys_inv=[action_key], out_keys_inv=[action_key])
        self.geometry, self.gains = geometry, gains
        self.kp, self.kd, self.u_max = gains.kp, gains.kd, gains.u_max
        self.velocities_key = velocities_key
        self.num_bins = geometry.num_bins
        self.register_buffer("centres", geometry.action_centres())

    def force(self, action: torch.Tensor, velocities: torch.Tensor) -> torch.Tensor:
        """action [*B, K] int64, velocities [*B, K, 2] -> force [*B, K, 2]"""
        offsets = self.centres.to(velocities.device)[action]
        return clip_norm(pd_control(offsets, velocities, kp=self.kp, kd=self.kd), self.u_max)

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        key = self.in_keys_inv[0]
        action = tensordict.get(key)
        if action.is_floating_point() or ((action < 0) | (action >= self.num_bins)).any():
            raise ValueError(f"{key!r} must hold action indices in [0, {self.num_bins})")
        tensordict.set(key, self.force(action.long(), tensordict.get(self.velocities_key)))
        return tensordict

    def transform_action_spec(self, action_spec: Composite) -> Composite:
        key = self.in_keys_inv[0]
        inner = action_spec[key]
        action_spec[key] = Categorical(self.num_bins, shape=inner.shape[:-1], dtype=torch.int64,
                                       device=inner.device)
        return action_spec

    def __repr__(self) -> str:
        return f"{type(self).__name__}(kp={self.kp}, kd={self.kd}, u_max={self.u_max}, P={self.num_bins})"


class PreviousAction(Transform):
    """Remembers each agent's last discrete action in ``("state", "previous_action")``
    [*B, K] int64, as the package's environments do for the ``previous_action`` observation
    block, so a :class:`~swarm_rl.transforms.NeighbourGraph` in the same ``Compose`` can
    append that block on any env (hold, action 0, after a reset; a partial reset keeps the
    other rows).

    Its inverse reads the policy's action on the way in, so in a ``Compose`` it goes after
    the transform that turns actions into forces (``WaypointController``), whose inverse
    runs before its own.

    Keyword Args:
        action_key: the discrete action entry [*B, K] the policy writes.
        num_bins: ``P``, the number of actions (for the spec).
    """

    def __init__(self, *, action_key=keys.ACTION, num_bins: int = BinGeometry().num_bins):
        if not (isinstance(num_bins, int) and num_bins > 0):
            raise ValueError(f"num_bins must be a positive int, got {num_bins!r}")
        super().__init__(in_keys_inv=[action_key], out_keys_inv=[action_key])
        self.action_key, self.num_bins = action_key, num_bins

    def _agents(self, spec: Composite | None = None) -> tuple[int, ...]:
        """``(*B, K)``, from the agents' group of the observation spec."""
        spec = self.parent.full_observation_spec if spec is None else spec
        return tuple(spec[keys.AGENTS].shape)

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get(self.action_key, None)
        if action is None:
            return tensordict
        if action.is_floating_point():
            raise ValueError(f"{self.action_key!r} must hold discrete actions: put PreviousAction after "
                             "the transform that turns them into forces")
        tensordict.set(("next", *keys.PREVIOUS_ACTION), action.long())  # the env merges it into its step
        return tensordict

    def _reset_env_preprocess(self, tensordict: TensorDictBase | None) -> TensorDictBase:
        shape = self._agents()
        if tensordict is None:
            tensordict = TensorDict(batch_size=self.parent.batch_size, device=self.parent.device)
        held = torch.zeros(shape, dtype=torch.int64, device=self.parent.device)
        return tensordict.set(keys.PREVIOUS_ACTION, keep_unreset(held, tensordict.get(keys.PREVIOUS_ACTION, None),
                                                                 tensordict.get(keys.RESET, None)))

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return tensordict_reset.set(keys.PREVIOUS_ACTION, tensordict.get(keys.PREVIOUS_ACTION))

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        shape = self._agents(observation_spec)
        if keys.STATE not in observation_spec.keys():
            observation_spec[keys.STATE] = Composite(shape=shape[:-1], device=observation_spec.device)
        observation_spec[keys.PREVIOUS_ACTION] = Categorical(self.num_bins, shape=shape, dtype=torch.int64,
                                                             device=observation_spec.device)
        return observation_spec

    def __repr__(self) -> str:
        return f"{type(self).__name__}(action_key={self.action_key}, P={self.num_bins})"
