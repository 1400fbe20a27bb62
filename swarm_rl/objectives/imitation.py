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

    ``keep_links`` > 0 adds ``keep_links * mean(-log P(allowed))``, the probability the
    policy gives the actions that keep every visibility link (``("agents",
    "allowed_actions")``, which the env emits with ``shield_labels``). The cross-entropy
    raises the expert's one action; this term lowers every link-breaking action, also
    where the policy's own choice differs from the label, so that its most likely action
    is one the connectivity shield would let through.

    Returns ``loss_imitation`` (to minimise: both terms) and ``agreement`` (fraction of
    agents whose most likely action is the expert's; no gradient); with the allowed actions
    in the segment also ``unsafe`` (fraction whose most likely action is not allowed).
    """

    def __init__(self, net: DistributedPolicyNet, *, hold_weight: float = 1.0, keep_links: float = 0.0):
        super().__init__()
        if not (math.isfinite(hold_weight) and hold_weight > 0):
            raise ValueError(f"hold_weight must be a finite number > 0, got {hold_weight!r}")
        if not (math.isfinite(keep_links) and keep_links >= 0):
            raise ValueError(f"keep_links must be a finite number >= 0, got {keep_links!r}")
        self.net = net
        self.keep_links = float(keep_links)
        weight = None  # the plain mean
        if hold_weight != 1.0:
            weight = torch.ones(net.num_bins, device=next(net.parameters()).device)
            weight[0] = hold_weight
        self.register_buffer("class_weight", weight, persistent=False)  # follows the loss's .to()

    @property
    def in_keys(self):
        links = [keys.ALLOWED_ACTIONS] if self.keep_links else []
        return [keys.OBSERVATION, keys.NEIGHBOUR_BINS, keys.MESSAGE, keys.IS_INIT, keys.EXPERT_ACTION, *links]

    @property
    def out_keys(self):
        return ["loss_imitation", "agreement"]

    def forward(self, segment: TensorDictBase) -> TensorDict:
        logits = unroll(self.net, segment)  # [N, l, K, P]
        expert = segment.get(keys.EXPERT_ACTION)  # [N, l, K]
        loss = F.cross_entropy(logits.flatten(0, -2), expert.flatten(), weight=self.class_weight)
        choice = logits.detach().argmax(-1)
        out = {"agreement": (choice == expert).float().mean()}
        allowed = segment.get(keys.ALLOWED_ACTIONS, None)  # [N, l, K, P] bool
        if self.keep_links and allowed is None:
            raise KeyError(f"keep_links > 0 needs {keys.ALLOWED_ACTIONS} in the segments (the env's shield_labels)")
        if allowed is not None:
            out["unsafe"] = (~allowed.gather(-1, choice.unsqueeze(-1))).float().mean()
            if self.keep_links:
                loss = loss + self.keep_links * link_keeping_term(logits, allowed)
        out["loss_imitation"] = loss
        return TensorDict(out, batch_size=[])


def link_keeping_term(logits: torch.Tensor, allowed: torch.Tensor) -> torch.Tensor:
    """``mean(-log P(allowed))`` of [..., P] logits over the rows that allow some action
    (the shield always allows one; a row allowing none adds nothing)."""
    some = allowed.any(-1)
    log_allowed = torch.logsumexp(logits.masked_fill(~allowed, -torch.inf), dim=-1) - torch.logsumexp(logits, dim=-1)
    terms = torch.where(some, -log_allowed, torch.zeros_like(log_allowed))
    return terms.sum() / some.sum().clamp(min=1)
