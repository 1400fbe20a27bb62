"""DAgger's mixture policy: with probability beta a swarm executes the expert's action."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from swarm_rl import keys


class ExpertMixture(TensorDictModuleBase):
    """Put after the learner's actor: for each swarm and step, with probability ``beta``,
    replace ``("agents", "action")`` by ``("agents", "expert_action")``. ``beta = 0`` (the
    paper's setting) leaves the learner in control; ``beta`` may be changed between batches.
    It lives in a float64 buffer (exactly the float it was set to), so a collector that
    syncs the policy's weights to its workers syncs ``beta`` with them.
    """

    def __init__(self, beta: float = 0.0):
        super().__init__()
        self.register_buffer("_beta", torch.zeros((), dtype=torch.float64, device="cpu"))  # read on the host
        self.beta = beta
        self.in_keys = [keys.ACTION, keys.EXPERT_ACTION]
        self.out_keys = [keys.ACTION]

    @property
    def beta(self) -> float:
        return self._beta.item()

    @beta.setter
    def beta(self, value: float) -> None:
        if not 0.0 <= value <= 1.0:
            raise ValueError(f"beta must lie in [0, 1], got {value!r}")
        self._beta.fill_(float(value))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        beta = self.beta
        if beta > 0:
            action, expert = tensordict.get(keys.ACTION), tensordict.get(keys.EXPERT_ACTION)
            use_expert = torch.rand(tensordict.batch_size, device=action.device) < beta
            tensordict.set(keys.ACTION, torch.where(use_expert.unsqueeze(-1), expert, action))
        return tensordict

    def __repr__(self) -> str:
        return f"{type(self).__name__}(beta={self.beta})"
