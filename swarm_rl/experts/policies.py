"""Control laws wrapped as TorchRL policies (the laws of each task: :mod:`swarm_rl.tasks`)."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from swarm_rl import keys
from swarm_rl.core.geometry import safe_norm


def present_entries(tensordict: TensorDictBase, optional_keys: Mapping[str, tuple]) -> dict:
    """``{argument: tensordict[key]}`` of the optional keys the tensordict holds."""
    found = {arg: tensordict.get(key, None) for arg, key in optional_keys.items()}
    return {arg: value for arg, value in found.items() if value is not None}


def hold_action(centres: torch.Tensor) -> int:
    """Index of "hold", the action centre at the origin; a ValueError unless there is one."""
    hold = (safe_norm(centres) == 0).nonzero().flatten()
    if hold.numel() != 1:
        raise ValueError(f"a guard and the hold policy need exactly one 'hold' action (a zero action centre), "
                         f"found {hold.numel()}")
    return int(hold)


HOLD = "hold"  # the do-nothing policy every task has (resolve_policy: guard:hold, shield:hold)


def _hold_everywhere(positions: torch.Tensor, centres: torch.Tensor) -> torch.Tensor:
    return torch.full(positions.shape[:-1], hold_action(centres), dtype=torch.int64, device=positions.device)


def hold_policy(centres: torch.Tensor) -> "LawPolicy":
    """Every agent holds, always: the control that shows what a wrapper does on its own
    (``guard:hold`` is the guard driving a policy that never moves)."""
    return LawPolicy(_hold_everywhere, [keys.POSITIONS], centres=centres, name=HOLD)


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
        optional = present_entries(tensordict, self.optional_keys)
        action = self.law(*(tensordict.get(key) for key in self.in_keys), self.centres, **optional)
        tensordict.set(keys.ACTION, action)
        return tensordict

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, in_keys={self.in_keys})"
