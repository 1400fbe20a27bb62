"""Control laws wrapped as TorchRL policies, and the registry of policies by name."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from swarm_rl import keys
from swarm_rl.experts.laws import (
    assignment_expert,
    averaging_law,
    circumcenter_law,
    rendezvous_expert,
)


class LawPolicy(TensorDictModuleBase):
    """A pure control law as a policy: reads ``in_keys``, writes ``("agents", "action")``.

    The law is called as ``law(*[td[k] for k in in_keys], centres, **optional)``; the in-keys
    say what the law is allowed to read (the distributed laws read positions only through
    the adjacency of each agent). ``optional_keys`` maps keyword arguments of the law to
    keys passed only when the tensordict holds them (faults: failed agents, noisy views).
    """

    def __init__(
        self,
        law: Callable[..., torch.Tensor],
        in_keys: Sequence,
        *,
        centres: torch.Tensor,
        name: str,
        optional_keys: Mapping[str, tuple] | None = None,
    ):
        super().__init__()
        self.law = law
        self.name = name
        self.optional_keys = dict(optional_keys or {})
        self.in_keys = list(in_keys)
        self.out_keys = [keys.ACTION]
        self.register_buffer("centres", centres.clone())

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        optional = {arg: tensordict.get(key, None) for arg, key in self.optional_keys.items()}
        optional = {arg: value for arg, value in optional.items() if value is not None}
        action = self.law(*(tensordict.get(key) for key in self.in_keys), self.centres, **optional)
        tensordict.set(keys.ACTION, action)
        return tensordict

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, in_keys={self.in_keys})"


_MEASURED = {"relative": keys.RELATIVE_POSITIONS}  # a noisy view replaces the exact offsets
POLICIES: dict[str, dict[str, tuple[Callable, tuple, dict]]] = {
    "rendezvous": {
        "centralized": (rendezvous_expert, (keys.POSITIONS,), {"failed": keys.FAILED}),
        "circumcenter": (circumcenter_law, (keys.POSITIONS, keys.ADJACENCY), _MEASURED),
        "averaging": (averaging_law, (keys.POSITIONS, keys.ADJACENCY), _MEASURED),
    },
    "particle_assignment": {
        "centralized": (assignment_expert, (keys.POSITIONS, keys.TARGETS), {}),
    },
}


def make_policy(name: str, env) -> LawPolicy:
    """The named policy for ``env``'s task (``env.task``), acting with its action centres;
    on an env with the sparse layout (``env.sparse``) the laws read the neighbour lists."""
    available = POLICIES[env.task]
    if name not in available:
        raise ValueError(
            f"unknown policy {name!r} for task {env.task!r}; available: {', '.join(available)}"
        )
    law, in_keys, optional_keys = available[name]
    if getattr(env, "sparse", False):  # the distributed laws read the neighbour lists instead
        in_keys = tuple(keys.NEIGHBOURS if key == keys.ADJACENCY else key for key in in_keys)
    return LawPolicy(law, in_keys, centres=env.action_centres, name=name, optional_keys=optional_keys)
