"""The multi-step, multi-agent network (MSMANN): the policy unrolled over a recorded segment.

A segment holds, for ``l`` consecutive steps of one batch of swarms, what the agents
observed, the neighbour bins (the recorded connectivity) and the expert's labels, plus the
message inflow the acting policy had at the segment's first step. Unrolling recomputes
every later message with gradients, so the loss at step ``t`` reaches the network's
outflow at every earlier step of the segment (truncated back-propagation through time).
No simulator is needed.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from swarm_rl import keys
from swarm_rl.modules.policy import DistributedPolicyNet


def unroll(net: DistributedPolicyNet, segment: TensorDictBase) -> torch.Tensor:
    """Logits of every agent at every step of the segments.

    Args:
        net: the distributed policy network.
        segment: TensorDict of batch shape [N, l] with ``("agents", "observation")``
            [N, l, K, obs_dim], ``("agents", "neighbour_bins")`` [N, l, K, K] (or, with
            neighbour lists ``("agents", "neighbours")`` [N, l, K, D], the sparse layout),
            ``("agents", "message")`` (only step 0 is read: the inflow the swarm started
            the segment with) and, optionally, ``"is_init"`` [N, l, 1] (an episode started
            at that step: its inflow is zero).

    Returns:
        [N, l, K, P] logits.
    """
    observation = segment.get(keys.OBSERVATION)
    bins = segment.get(keys.NEIGHBOUR_BINS)
    lists = segment.get(keys.NEIGHBOURS, None)  # the sparse layout: bins [N, l, K, D] with lists
    is_init = segment.get(keys.IS_INIT, None)
    inflow = segment.get(keys.MESSAGE)[:, 0].detach()
    logits = []
    for t in range(segment.shape[1]):
        if is_init is not None and bool(is_init[:, t].any()):  # most steps start no episode
            first = is_init[:, t].reshape(-1, *([1] * (inflow.ndim - 1)))
            inflow = torch.where(first, 0.0, inflow)
        step_logits, inflow = net.step(observation[:, t], inflow, bins[:, t],
                                       neighbours=None if lists is None else lists[:, t])
        logits.append(step_logits)
    return torch.stack(logits, dim=1)


class UnrollModule(TensorDictModuleBase):
    """:func:`unroll` on TensorDicts: writes the logits ``[N, l, K, P]`` of a batch of
    segments, so a torchrl loss (``ClipPPOLoss``) recomputes log-probabilities through the
    messages (the actor of ``make_actor(net, module=UnrollModule(net))``)."""

    def __init__(self, net: DistributedPolicyNet):
        super().__init__()
        self.net = net
        self.in_keys = [keys.OBSERVATION, keys.NEIGHBOUR_BINS, keys.MESSAGE, keys.IS_INIT]
        self.out_keys = [keys.LOGITS]

    def forward(self, segment: TensorDictBase) -> TensorDictBase:
        segment.set(keys.LOGITS, unroll(self.net, segment))
        return segment
