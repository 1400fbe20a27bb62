"""The message channel between neighbours and its faults.

A perfect channel delivers what :func:`~swarm_rl.modules.routing.route` says. The faults
of a real radio are options of the channel, applied per directed link and per step:

- ``dropout``: each message ``j -> i`` is lost with probability ``p``;
- ``noise``: each delivered message gets Gaussian noise of standard deviation ``sigma``
  on every component (before the per-bin average);
- silent senders: failed agents (``("agents", "failed")``) send nothing.

With every fault at zero the channel is exactly ``route`` and draws no random numbers.
"""

from __future__ import annotations

import torch

from swarm_rl.modules.routing import route


def _probability(name: str, value: float) -> float:
    if not (isinstance(value, (int, float)) and 0.0 <= value <= 1.0):
        raise ValueError(f"{name} must be a probability in [0, 1], got {value!r}")
    return float(value)


class MessageChannel:
    """Routes messages with per-link dropout, per-message noise and silent senders.

    Keyword Args:
        dropout: probability that one message ``j -> i`` is lost at one step.
        noise: standard deviation of the Gaussian noise added to each delivered message.
        seed: seed of the channel's ``torch.Generator``.
    """

    def __init__(self, *, dropout: float = 0.0, noise: float = 0.0, seed: int = 0):
        self.dropout = _probability("dropout", dropout)
        if not (isinstance(noise, (int, float)) and noise >= 0):
            raise ValueError(f"noise must be a standard deviation >= 0, got {noise!r}")
        self.noise = float(noise)
        self.generator = torch.Generator(device="cpu").manual_seed(int(seed))  # CPU draws: alike on every device

    @property
    def perfect(self) -> bool:
        return self.dropout == 0.0 and self.noise == 0.0

    def delivered(
        self, neighbour_bins: torch.Tensor, silent: torch.Tensor | None, neighbours: torch.Tensor | None = None
    ) -> torch.Tensor | None:
        """Bool of the shape of ``neighbour_bins`` ([*B, K, K], or [*B, K, D] with the
        neighbour lists ``neighbours``), ``True`` where ``i`` receives ``j``'s message;
        ``None``: every link. The two layouts draw the dropout of different link sets, so
        they lose different messages for one seed."""
        if self.dropout == 0.0 and silent is None:
            return None
        shape = neighbour_bins.shape
        links = torch.ones(shape, dtype=torch.bool, device=neighbour_bins.device)
        if self.dropout > 0.0:
            draw = torch.rand(shape, generator=self.generator, device="cpu").to(neighbour_bins.device)
            links &= draw >= self.dropout
        if silent is not None and neighbours is None:  # [*B, K]: sender j is silent for every receiver
            links &= ~silent.unsqueeze(-2)
        elif silent is not None:  # the silence of each listed neighbour (padding: not silent)
            padded = torch.cat([silent, silent.new_zeros(*silent.shape[:-1], 1)], dim=-1)  # [*B, K + 1]
            links &= ~padded.gather(-1, neighbours.flatten(-2)).view(shape)
        return links

    def corrupt(self, messages: torch.Tensor) -> torch.Tensor:
        """[E, n] delivered messages with the channel's noise."""
        if self.noise == 0.0:
            return messages
        draw = torch.randn(messages.shape, generator=self.generator, dtype=messages.dtype, device="cpu")
        return messages + self.noise * draw.to(messages.device)

    def __call__(
        self,
        message_out: torch.Tensor,
        neighbour_bins: torch.Tensor,
        *,
        reduce: str,
        self_messages: bool,
        silent: torch.Tensor | None = None,
        neighbours: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """``route`` through this channel; ``silent`` [*B, K] bool marks agents that send
        nothing; ``neighbours``: the neighbour lists of the sparse layout."""
        return route(
            message_out,
            neighbour_bins,
            neighbours=neighbours,
            reduce=reduce,
            self_messages=self_messages,
            delivered=self.delivered(neighbour_bins, silent, neighbours),
            corrupt=None if self.noise == 0.0 else self.corrupt,
        )

    def __repr__(self) -> str:
        return f"{type(self).__name__}(dropout={self.dropout}, noise={self.noise})"
