"""Message routing between neighbours through the radial bins (paper eq. 5-6).

Agent ``j`` sends ``message_out[j, q]`` to every neighbour ``i`` lying in its bin ``q``;
agent ``i`` averages what arrives from the neighbours in each of its own bins ``p``:

    message_in[i, p] = mean_{j in bin p of i} message_out[j, bin of i seen from j]

and an empty bin receives zeros. ``reduce="sum"`` then sums the ``P`` per-bin inflows into
one vector (the paper's rendezvous variant). The computation runs on the edge list of the
graph, so it costs ``O(edges * n)`` and is differentiable in ``message_out``; the same
function serves acting and the training unroll. The graph comes either as the dense
``[*B, K, K]`` bins or as neighbour lists (the sparse layout of large swarms,
:mod:`swarm_rl.core.neighbours`); both give the same links in the same order, so the same
inflow.
"""

from __future__ import annotations

from collections.abc import Callable

import torch


def _dense_links(neighbour_bins: torch.Tensor, k: int, p: int):
    """Links ``j -> i`` of a ``[*B, K, K]`` bins tensor: flat (b, i), j, b, the bin p of j in
    i's view and q of i in j's view ([E] each, ordered by (b, i, j)), and each link's
    position in ``neighbour_bins``."""
    bins = neighbour_bins.reshape(-1)  # [(b, i, j)]
    edges = (bins < p).nonzero().squeeze(-1)  # i sees j
    b_i = edges.div(k, rounding_mode="floor")  # flat (b, i)
    j = edges - b_i * k
    b = b_i.div(k, rounding_mode="floor")
    i = b_i - b * k
    q = bins.index_select(0, (b * k + j) * k + i)  # bin of i in j's view
    return b_i, j, b, bins.index_select(0, edges), q, edges


def _list_links(neighbours: torch.Tensor, neighbour_bins: torch.Tensor, k: int, p: int):
    """:func:`_dense_links` of neighbour lists ``[*B, K, D]`` (ascending, so the same links in
    the same order); ``q`` is found by a search of the reverse link ``(b, j, i)``."""
    bins = neighbour_bins.reshape(-1)  # [(b, i, d)]
    edges = (bins < p).nonzero().squeeze(-1)
    b_i = edges.div(neighbours.shape[-1], rounding_mode="floor")  # flat (b, i)
    j = neighbours.reshape(-1).index_select(0, edges)
    b = b_i.div(k, rounding_mode="floor")
    i = b_i - b * k
    link = b_i * k + j  # ascending: the lists are sorted
    reverse = (b * k + j) * k + i
    p_ij = bins.index_select(0, edges)
    if not len(link):  # nobody sees anybody
        return b_i, j, b, p_ij, p_ij, edges
    at = torch.searchsorted(link, reverse).clamp_(max=len(link) - 1)
    found = link.index_select(0, at) == reverse
    q = torch.where(found, p_ij.index_select(0, at), p)  # P: j does not see i
    return b_i, j, b, p_ij, q, edges


def route(
    message_out: torch.Tensor,
    neighbour_bins: torch.Tensor,
    *,
    neighbours: torch.Tensor | None = None,
    reduce: str = "mean",
    self_messages: bool = False,
    delivered: torch.Tensor | None = None,
    corrupt: Callable[[torch.Tensor], torch.Tensor] | None = None,
) -> torch.Tensor:
    """Deliver every agent's per-bin outflow to its neighbours.

    Args:
        message_out: [*B, K, P, n] what each agent sends towards each of its bins.
        neighbour_bins: [*B, K, K] int64, ``bins[i, j]`` the bin of ``j`` in ``i``'s view,
            ``P`` where ``j`` is not a neighbour of ``i``; with ``neighbours``, the sparse
            layout [*B, K, D] instead (:mod:`swarm_rl.core.neighbours`).
        neighbours: [*B, K, D] int64 neighbour lists (ascending, padded with ``K``), or
            ``None`` for the dense layout. Both layouts give the same inflow.
        reduce: ``"mean"`` returns the per-bin inflow [*B, K, P, n]; ``"sum"`` sums it over
            the bins, [*B, K, n].
        self_messages: agent ``i`` also receives its own bin-0 outflow, in its bin 0 (an
            agent lies at its own position).
        delivered: optional bool of the shape of ``neighbour_bins``: which links carry
            their message this step (faults).

    Returns:
        The inflow of every agent at the next step.
    """
    if reduce not in ("mean", "sum"):
        raise ValueError(f"reduce must be 'mean' or 'sum', got {reduce!r}")
    *batch, k, p, n = message_out.shape
    if neighbours is None and neighbour_bins.shape != (*batch, k, k):
        raise ValueError(
            f"neighbour_bins must have shape {[*batch, k, k]} to match message_out "
            f"{list(message_out.shape)}, got {list(neighbour_bins.shape)}"
        )
    if neighbours is not None and (neighbours.shape[:-1] != (*batch, k) or neighbours.shape != neighbour_bins.shape):
        raise ValueError(
            f"neighbours and neighbour_bins must both have shape {[*batch, k, 'D']} to match message_out "
            f"{list(message_out.shape)}, got {list(neighbours.shape)} and {list(neighbour_bins.shape)}"
        )
    if delivered is not None and delivered.shape != neighbour_bins.shape:
        raise ValueError(
            f"delivered must have the shape of neighbour_bins {list(neighbour_bins.shape)}, "
            f"got {list(delivered.shape)}"
        )
    if n == 0:  # the no-communication policy: nothing to deliver
        zeros = message_out.new_zeros(*batch, k, p, 0)
        return zeros.sum(-2) if reduce == "sum" else zeros
    out = message_out.reshape(-1, n)  # [(b, j, q), n]
    if neighbours is None:
        b_i, j, b, p_ij, q, edges = _dense_links(neighbour_bins, k, p)
    else:
        b_i, j, b, p_ij, q, edges = _list_links(neighbours, neighbour_bins, k, p)
    sent = q < p  # j sees i too (always, for a symmetric graph)
    if delivered is not None:
        sent &= delivered.reshape(-1).index_select(0, edges)
    if not bool(sent.all()):  # a link one way only, or a message lost: drop it
        kept = sent.nonzero().squeeze(-1)
        b_i, j, b, p_ij, q = (t.index_select(0, kept) for t in (b_i, j, b, p_ij, q))
    slot = b_i * p + p_ij  # flat (b, i, p): where i files it
    messages = out.index_select(0, ((b * k + j) * p + q))  # [E, n]
    if corrupt is not None:
        messages = corrupt(messages)
    if self_messages:
        own = torch.arange(out.shape[0] // p, device=out.device)  # flat (b, i)
        slot = torch.cat([slot, own * p])
        messages = torch.cat([messages, out.index_select(0, own * p)])
    total = out.new_zeros(out.shape[0], n).index_add(0, slot, messages)
    count = out.new_zeros(out.shape[0]).index_add(0, slot, torch.ones_like(slot, dtype=out.dtype))
    inflow = (total / count.clamp_min(1).unsqueeze(-1)).view(*batch, k, p, n)
    return inflow.sum(-2) if reduce == "sum" else inflow
