"""``ExpertLabels``: the centralized expert's action for every agent, as a transform.

The label is what the task's expert (``swarm_rl.experts.laws``, the code the environments
call) would do from the global state: head for the centre of the smallest enclosing circle
of the working agents (rendezvous) or for the bottleneck-assigned target (particle
assignment), as the nearest of the ``P`` action centres.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import Categorical, Composite
from torchrl.envs import Transform

from swarm_rl import keys
from swarm_rl.core.geometry import action_centres, num_bins
from swarm_rl.experts.laws import assignment_expert, rendezvous_expert
from swarm_rl.transforms._specs import agent_count, finite, set_agent_entry

TASKS = ("rendezvous", "particle_assignment")


class ExpertLabels(Transform):
    """Writes ``("agents", "expert_action")`` [*B, K] from positions (and targets).

    Keyword Args:
        task: ``"rendezvous"`` or ``"particle_assignment"``.
        d_lim, r_in, num_sectors: the bins' geometry, which fixes the action centres.
        positions_key: per-agent positions [*B, K, 2].
        targets_key: targets [*B, K, 2] (particle assignment).
        failed_key: optional [*B, K] bool of failed agents (rendezvous leaves them out).
    """

    def __init__(
        self,
        *,
        task: str,
        d_lim: float = 1.0,
        r_in: float = 0.2,
        num_sectors: int = 8,
        positions_key=keys.POSITIONS,
        targets_key=keys.TARGETS,
        failed_key=keys.FAILED,
    ):
        if task not in TASKS:
            raise ValueError(f"task must be one of {TASKS}, got {task!r}")
        in_keys = [positions_key] + ([targets_key] if task == "particle_assignment" else [])
        super().__init__(in_keys=in_keys, out_keys=[keys.EXPERT_ACTION])
        self.task, self.failed_key = task, failed_key
        self.num_bins = num_bins(num_sectors)
        self.register_buffer("centres", action_centres(r_in=r_in, d_lim=d_lim, num_sectors=num_sectors))

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        positions = finite(next_tensordict.get(self.in_keys[0]), self.in_keys[0])
        centres = self.centres.to(positions.device)
        if self.task == "rendezvous":
            label = rendezvous_expert(positions, centres, failed=next_tensordict.get(self.failed_key, None))
        else:
            targets = finite(next_tensordict.get(self.in_keys[1]), self.in_keys[1])
            label = assignment_expert(positions, targets, centres)
        next_tensordict.set(self.out_keys[0], label)
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        k = agent_count(observation_spec, self.in_keys[0])
        shape = (*observation_spec.shape, k)
        set_agent_entry(observation_spec, self.out_keys[0],
                        Categorical(self.num_bins, shape=shape, dtype=torch.int64, device=observation_spec.device))
        return observation_spec

    def __repr__(self) -> str:
        return f"{type(self).__name__}(task={self.task!r}, positions_key={self.in_keys[0]})"
