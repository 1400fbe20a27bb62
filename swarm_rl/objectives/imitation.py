"""Imitation of the centralized expert through the unrolled messages (paper eq. 12)."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase
from torchrl.objectives import LossModule

from swarm_rl import keys
from swarm_rl.modules.policy import DistributedPolicyNet
from swarm_rl.modules.unroll import unroll


class ImitationLoss(LossModule):
    """``J_truncated``: mean cross-entropy to the expert's action over agents, steps of the
    segment and segments, with the messages recomputed by :func:`unroll`.

    ``hold_weight`` scales the terms whose label is action 0 ("hold") against the others'
    1 (a weighted mean, torch's ``cross_entropy(weight=)``); 1 is the plain mean.

    Returns ``loss_imitation`` (to minimise) and ``agreement`` (fraction of agents whose
    most likely action is the expert's; no gradient).
    """

    def __init__(self, net: DistributedPolicyNet, *, hold_weight: float = 1.0):
        super().__init__()
        if not (math.isfinite(hold_weight) and hold_weight > 0):
            raise ValueError(f"hold_weight must be a finite number > 0, got {hold_weight!r}")
        self.net = net
        weight = None  # the plain mean
        if hold_weight != 1.0:
            weight = torch.ones(net.num_bins, device=next(net.parameters()).device)
            weight[0] = hold_weight
        self.register_buffer("class_weight", weight, persistent=False)  # follows the loss's .to()

    @property
    def in_keys(self):
        return [keys.OBSERVATION, keys.NEIGHBOUR_BINS, keys.MESSAGE, keys.IS_INIT, keys.EXPERT_ACTION]

    @property
    def out_keys(self):
        return ["loss_imitation", "agreement"]

    def forward(self, segment: TensorDictBase) -> TensorDict:
        logits = unroll(self.net, segment)  # [N, l, K, P]
        expert = segment.get(keys.EXPERT_ACTION)  # [N, l, K]
        loss = F.cross_entropy(logits.flatten(0, -2), expert.flatten(), weight=self.class_weight)
        agreement = (logits.detach().argmax(-1) == expert).float().mean()
        return TensorDict({"loss_imitation": loss, "agreement": agreement}, batch_size=[])
