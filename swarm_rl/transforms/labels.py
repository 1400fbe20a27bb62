"""``ExpertLabels``: the centralized expert's action for every agent, as a transform.

The label is what the task's expert (:attr:`swarm_rl.tasks.Task.expert`, the law the
environments call) would do from the global state, e.g. head for the centre of the
smallest enclosing circle of the working agents (rendezvous) or for the bottleneck-assigned
target (particle assignment), as the nearest of the ``P`` action centres.
"""

from __future__ import annotations

from collections.abc import Mapping

import torch
from tensordict import TensorDictBase
from torchrl.data import Categorical, Composite
from torchrl.envs import Transform

from swarm_rl import keys
from swarm_rl.core.records import BinGeometry, Gains
from swarm_rl.experts.policies import present_entries
from swarm_rl.tasks import get_task
from swarm_rl.transforms._specs import agent_count, finite, set_agent_entry


class ExpertLabels(Transform):
    """Writes ``("agents", "expert_action")`` [*B, K] from what the task's expert reads.

    Keyword Args:
        task: a registered task's name (``swarm-rl tasks``).
        geometry: the bins' geometry, which fixes the action centres
            (:class:`~swarm_rl.core.records.BinGeometry`).
        gains: the controller (:class:`~swarm_rl.core.records.Gains`), for experts that
            predict the motion (guided navigation's).
        positions_key: per-agent positions [*B, K, 2] (default ``("state", "positions")``).
        targets_key: the targets [*B, K, 2] (particle assignment).
        failed_key: optional [*B, K] bool of failed agents (rendezvous leaves them out).
        renames: further keys of the expert's inputs, ``{the env's key: this pipeline's key}``.
        neighbours: ``"dense"`` (default) or ``"sparse"``: the graph an expert that reads one
            finds as the adjacency or as neighbour lists (``NeighbourGraph``'s option).
    """

    def __init__(
        self,
        *,
        task: str,
        geometry: BinGeometry = BinGeometry(),
        gains: Gains = Gains(),
        positions_key=keys.POSITIONS,
        targets_key=keys.TARGETS,
        failed_key=keys.FAILED,
        renames: Mapping | None = None,
        neighbours: str = "dense",
    ):
        if neighbours not in ("dense", "sparse"):
            raise ValueError(f"neighbours must be 'dense' or 'sparse', got {neighbours!r}")
        spec = get_task(task).expert
        graph = keys.NEIGHBOURS if neighbours == "sparse" else keys.ADJACENCY
        where = {keys.POSITIONS: positions_key, keys.TARGETS: targets_key, keys.FAILED: failed_key,
                 keys.ADJACENCY: graph, **(renames or {})}
        super().__init__(in_keys=[where.get(key, key) for key in spec.in_keys], out_keys=[keys.EXPERT_ACTION])
        self.task, self.law = task, spec.bind(geometry, gains)
        self.optional_keys = {arg: where.get(key, key) for arg, key in spec.optional_keys.items()}
        self.num_bins = geometry.num_bins
        self.register_buffer("centres", geometry.action_centres())

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        inputs = []
        for key in self.in_keys:
            value = next_tensordict.get(key, None)
            if value is None:
                raise ValueError(f"ExpertLabels({self.task}): the tensordict has no {key!r} (see renames)")
            inputs.append(finite(value, key) if value.is_floating_point() else value)
        optional = present_entries(next_tensordict, self.optional_keys)
        label = self.law(*inputs, self.centres.to(inputs[0].device), **optional)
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
        return f"{type(self).__name__}(task={self.task!r}, in_keys={self.in_keys})"
