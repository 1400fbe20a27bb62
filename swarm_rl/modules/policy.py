"""The distributed policy pi_d: one network shared by every agent, messages as state.

``DistributedPolicyNet`` is a plain ``nn.Module`` on per-agent tensors (any number of
agents, any batch shape). ``MessagePassingModule`` wraps it for TensorDicts: it reads the
observation, the inflow of messages (recurrent state ``("agents", "message")``, zeroed on
the first step of an episode through ``"is_init"``) and the neighbour bins, and writes the
logits and the next step's inflow. ``make_actor`` adds the categorical action;
``make_primer`` the ``TensorDictPrimer`` that creates the message state at reset.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn
from torchrl.data import Composite, Unbounded
from torchrl.envs import TensorDictPrimer
from torchrl.modules import MLP, ProbabilisticActor

from swarm_rl import keys
from swarm_rl.modules.channel import MessageChannel
from swarm_rl.modules.routing import route

# the aggregation of a model -> how route() reduces the messages filed in one bin
BIN_REDUCE = {"sum": "sum", "concat": "mean"}
AGGREGATES = tuple(BIN_REDUCE)
INPUT_NORMS = ("normalized", "raw")


def _checked_scales(scales, num_blocks: int) -> tuple[float | None, ...]:
    scales = tuple(scales)
    ok = len(scales) == num_blocks and all(
        scale is None or (isinstance(scale, (int, float)) and not isinstance(scale, bool) and scale > 0)
        for scale in scales)
    if not ok:
        raise ValueError(f"block_scales must give None or a positive factor for each of the {num_blocks} "
                         f"observation blocks, got {list(scales)!r}")
    return tuple(None if scale is None else float(scale) for scale in scales)


class DistributedPolicyNet(nn.Module):
    """``(observation, inflow) -> (logits over P actions, outflow [P, n])`` for one agent.

    Keyword Args:
        obs_dim: length of the observation (a multiple of ``num_bins``: one block of bin
            counts per kind of thing seen).
        num_bins: ``P``.
        comm_size: message size ``n``; 0 is the policy without communication.
        aggregate: ``"sum"`` (the inflow is the sum of the per-bin means, ``n`` values, the
            paper's rendezvous variant) or ``"concat"`` (all ``P x n`` per-bin means).
        hidden: widths of the hidden layers.
        input_norm: ``"normalized"`` feeds, per block and bin, whether it is occupied and
            the fraction of the block's count in it (generalises across K); ``"raw"`` feeds
            the paper's counts.
        self_messages: agents also receive their own bin-0 outflow.
        block_scales: per ``P``-wide block of the observation, ``None`` for a block of
            counts (fed as ``input_norm`` says) or the factor by which a block of values is
            multiplied (fed as it is otherwise); ``None`` (default): every block holds counts.
            An env's :attr:`~swarm_rl.envs.SwarmEnv.observation_scales` gives them.
    """

    def __init__(
        self,
        *,
        obs_dim: int,
        num_bins: int,
        comm_size: int,
        aggregate: str = "sum",
        hidden: Sequence[int] = (32, 32),
        input_norm: str = "normalized",
        self_messages: bool = False,
        block_scales: Sequence[float | None] | None = None,
    ):
        super().__init__()
        if aggregate not in AGGREGATES:
            raise ValueError(f"aggregate must be one of {AGGREGATES}, got {aggregate!r}")
        if input_norm not in INPUT_NORMS:
            raise ValueError(f"input_norm must be one of {INPUT_NORMS}, got {input_norm!r}")
        if obs_dim % num_bins:
            raise ValueError(f"obs_dim ({obs_dim}) must be a multiple of num_bins ({num_bins})")
        if comm_size < 0:
            raise ValueError(f"comm_size must be >= 0, got {comm_size}")
        self.obs_dim, self.num_bins, self.comm_size = obs_dim, num_bins, comm_size
        self.aggregate, self.input_norm, self.self_messages = aggregate, input_norm, self_messages
        self.hidden = tuple(hidden)
        self.block_scales = None if block_scales is None else _checked_scales(block_scales, obs_dim // num_bins)
        count_width = 2 if input_norm == "normalized" else 1
        features = sum(num_bins * (count_width if scale is None else 1) for scale in self.scales)
        inflow = comm_size * (1 if aggregate == "sum" else num_bins)
        self.mlp = MLP(
            in_features=features + inflow,
            out_features=num_bins * (1 + comm_size),
            num_cells=list(hidden),
            activation_class=nn.ReLU,
        )

    @property
    def scales(self) -> tuple[float | None, ...]:
        """:attr:`block_scales`, ``None`` for every block when not given."""
        return self.block_scales or (None,) * (self.obs_dim // self.num_bins)

    @property
    def inflow_shape(self) -> tuple[int, ...]:
        """Per-agent shape of the recurrent message state."""
        return (self.comm_size,) if self.aggregate == "sum" else (self.num_bins, self.comm_size)

    def config(self) -> dict:
        """Everything needed to rebuild this network (stored in checkpoints)."""
        return {
            "obs_dim": self.obs_dim, "num_bins": self.num_bins, "comm_size": self.comm_size,
            "aggregate": self.aggregate, "hidden": list(self.hidden), "input_norm": self.input_norm,
            "self_messages": self.self_messages,
            **({} if self.block_scales is None else {"block_scales": list(self.block_scales)}),
        }

    def features(self, observation: torch.Tensor) -> torch.Tensor:
        if self.block_scales is not None:
            blocks = observation.unflatten(-1, (-1, self.num_bins)).unbind(-2)
            return torch.cat([self._counts(block) if scale is None else block * scale
                              for block, scale in zip(blocks, self.block_scales)], dim=-1)
        return self._counts(observation)

    def _counts(self, observation: torch.Tensor) -> torch.Tensor:
        """Blocks of counts [..., m P] -> their features (``input_norm``)."""
        if self.input_norm == "raw":
            return observation
        blocks = observation.unflatten(-1, (-1, self.num_bins))  # [..., blocks, P]
        fraction = blocks / blocks.sum(-1, keepdim=True).clamp_min(1)
        return torch.cat([(blocks > 0).to(observation.dtype), fraction], dim=-1).flatten(-2)

    def forward(self, observation: torch.Tensor, inflow: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """observation [..., obs_dim], inflow [..., *inflow_shape] ->
        logits [..., P], outflow [..., P, n] (in [-1, 1])"""
        x = torch.cat([self.features(observation), inflow.flatten(observation.ndim - 1)], dim=-1)
        y = self.mlp(x)
        logits = y[..., : self.num_bins]
        outflow = torch.tanh(y[..., self.num_bins :]).unflatten(-1, (self.num_bins, self.comm_size))
        return logits, outflow

    def step(
        self,
        observation,
        inflow,
        neighbour_bins,
        *,
        neighbours: torch.Tensor | None = None,
        channel: MessageChannel | None = None,
        silent: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """One communication cycle of the whole swarm: logits now, inflow at the next step.

        observation [*B, K, obs_dim], inflow [*B, K, *inflow_shape], neighbour_bins [*B, K, K]
        (or, with the neighbour lists ``neighbours`` [*B, K, D], the sparse layout [*B, K, D]);
        ``channel`` (faults) and ``silent`` ([*B, K] bool, agents that send nothing) are
        optional; without them the messages go through :func:`route` unchanged.
        """
        logits, outflow = self(observation, inflow)
        reduce = BIN_REDUCE[self.aggregate]
        if channel is None and silent is None:
            return logits, route(outflow, neighbour_bins, neighbours=neighbours, reduce=reduce,
                                 self_messages=self.self_messages)
        channel = channel or MessageChannel()
        return logits, channel(
            outflow, neighbour_bins, reduce=reduce, self_messages=self.self_messages, silent=silent,
            neighbours=neighbours,
        )


class MessagePassingModule(TensorDictModuleBase):
    """``DistributedPolicyNet.step`` on TensorDicts, with the message as recurrent state.

    An optional :class:`MessageChannel` injects communication faults; agents marked in
    ``("agents", "failed")`` (when the key is present) send nothing. Where the tensordict
    holds neighbour lists ``("agents", "neighbours")`` (an env's sparse layout) the bins are
    read as lists.
    """

    def __init__(
        self, net: DistributedPolicyNet, *, channel: MessageChannel | None = None, observation_key=keys.OBSERVATION
    ):
        super().__init__()
        self.net = net
        self.channel = channel
        self.observation_key = observation_key
        self.in_keys = [observation_key, keys.NEIGHBOUR_BINS, keys.MESSAGE, keys.IS_INIT]
        self.out_keys = [keys.LOGITS, ("next", *keys.MESSAGE)]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        observation = tensordict.get(self.observation_key)
        if observation.shape[-1] != self.net.obs_dim:
            raise ValueError(f"{self.observation_key!r} has {observation.shape[-1]} entries per agent but the policy "
                             f"reads {self.net.obs_dim} (the bin counts and its observation blocks: make the env "
                             "with the checkpoint's observe)")
        inflow = tensordict.get(keys.MESSAGE, None)
        if inflow is None:  # no primer (a plain env): the episode starts without messages
            inflow = observation.new_zeros(*observation.shape[:-1], *self.net.inflow_shape)
        is_init = tensordict.get(keys.IS_INIT, None)
        if is_init is not None:  # [*B, 1] -> broadcast over agents and message dims
            first = is_init.reshape(*is_init.shape[:-1], *([1] * (inflow.ndim - is_init.ndim + 1)))
            inflow = torch.where(first, 0.0, inflow)
        logits, next_inflow = self.net.step(
            observation,
            inflow,
            tensordict.get(keys.NEIGHBOUR_BINS),
            neighbours=tensordict.get(keys.NEIGHBOURS, None),
            channel=self.channel,
            silent=tensordict.get(keys.FAILED, None),
        )
        tensordict.set(keys.LOGITS, logits)
        tensordict.set(("next", *keys.MESSAGE), next_inflow)
        return tensordict


def make_actor(
    net: DistributedPolicyNet,
    *,
    channel: MessageChannel | None = None,
    observation_key=keys.OBSERVATION,
    log_prob: bool = False,
    module: TensorDictModuleBase | None = None,
) -> ProbabilisticActor:
    """Samples ``("agents", "action")`` from the logits (mode under deterministic exploration);
    with ``log_prob`` also writes ``("agents", "action_log_prob")``. ``channel`` carries the
    messages (default: a perfect one); ``observation_key`` is where the bin counts are
    (another env's pipeline may keep its own observation). ``module`` replaces the one-step
    :class:`MessagePassingModule` that computes the logits (PPO passes the unroll)."""
    if module is None:
        module = MessagePassingModule(net, channel=channel, observation_key=observation_key)
    return ProbabilisticActor(
        module,
        in_keys={"logits": keys.LOGITS},
        out_keys=[keys.ACTION],
        distribution_class=torch.distributions.Categorical,
        return_log_prob=log_prob,
        log_prob_key=keys.ACTION_LOG_PROB,
    )


def make_primer(net: DistributedPolicyNet, num_agents: int, *, device: torch.device | str | None = None
                ) -> TensorDictPrimer:
    """Creates the zero message state ``("agents", "message")`` at every reset (on ``device``;
    ``None``: the env's)."""
    return message_primer(net.inflow_shape, num_agents, device=device)


def message_primer(inflow_shape: Sequence[int], num_agents: int, *, device: torch.device | str | None = None
                   ) -> TensorDictPrimer:
    """:func:`make_primer` from the per-agent message shape alone (``net.inflow_shape``), for
    code that builds environments without the network (collection workers)."""
    message = Unbounded(shape=(num_agents, *inflow_shape), device=device)
    spec = Composite({keys.AGENTS: Composite(message=message, shape=(num_agents,), device=device)}, device=device)
    return TensorDictPrimer(spec, reset_key="_reset", expand_specs=True)
