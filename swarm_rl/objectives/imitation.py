"""Imitation of the centralized expert through the unrolled messages (paper eq. 12)."""

from __future__ import annotations

import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase
from torchrl.objectives import LossModule

from swarm_rl import keys
from swarm_rl.modules.policy import DistributedPolicyNet
from swarm_rl.modules.unroll import unroll


class ImitationLoss(LossModule):
    """``J_truncated``: mean cross-entropy to the expert's action over agents, steps of the
    segment and segments, with the messages recomputed by :func:`unroll`.

    Returns ``loss_imitation`` (to minimise) and ``agreement`` (fraction of agents whose
    most likely action is the expert's; no gradient).
    """

    def __init__(self, net: DistributedPolicyNet):
        super().__init__()
        self.net = net

    @property
    def in_keys(self):
        return [keys.OBSERVATION, keys.NEIGHBOUR_BINS, keys.MESSAGE, keys.IS_INIT, keys.EXPERT_ACTION]

    @property
    def out_keys(self):
        return ["loss_imitation", "agreement"]

    def forward(self, segment: TensorDictBase) -> TensorDict:
        logits = unroll(self.net, segment)  # [N, l, K, P]
        expert = segment.get(keys.EXPERT_ACTION)  # [N, l, K]
        loss = F.cross_entropy(logits.flatten(0, -2), expert.flatten())
        agreement = (logits.detach().argmax(-1) == expert).float().mean()
        return TensorDict({"loss_imitation": loss, "agreement": agreement}, batch_size=[])
