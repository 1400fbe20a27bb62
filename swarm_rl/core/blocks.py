"""Optional observation blocks any task can add to an agent's observation.

Each block has ``P`` entries, one per bin (or action), and holds small integers, so the
replay buffer stores it exactly:

- ``agent_ranges``: per bin, how far the farthest visible neighbour in it is, in steps of
  ``d_lim / RANGE_STEPS`` rounded up (``1 .. RANGE_STEPS``; ``0``: nobody in the bin). The
  counts say where the neighbours are; the ranges say which of them are about to leave the
  visibility radius, which is what an agent needs to keep its links.
- ``previous_action``: the agent's own last action, one-hot (hold before the first step).
  With the waypoint controller, an agent's velocity follows from its recent actions.

A robot builds both from what it senses and did (``examples/onboard_agent.py``), with the
same arithmetic: the relative offset ``s_j - s_i``, its squared norm ``x x + y y``, the root.
"""

from __future__ import annotations

import torch

RANGE_STEPS = 16
BLOCKS = ("agent_ranges", "previous_action")
SCALES = {"agent_ranges": 1.0 / RANGE_STEPS, "previous_action": 1.0}  # what a network multiplies them by


def range_steps(distance: torch.Tensor, d_lim: float) -> torch.Tensor:
    """Distances within ``d_lim`` -> ``1 .. RANGE_STEPS`` (float32): ``ceil(d * RANGE_STEPS / d_lim)``."""
    return torch.ceil(distance * RANGE_STEPS / d_lim).clamp(1, RANGE_STEPS)


def agent_ranges(positions: torch.Tensor, graph: torch.Tensor, bins: torch.Tensor, *, d_lim: float,
                 num_bins: int) -> torch.Tensor:
    """The ``agent_ranges`` block [*B, K, P] float32.

    positions [*B, K, 2]; graph and bins in either layout: the adjacency [*B, K, K] bool and
    neighbour bins [*B, K, K], or neighbour lists [*B, K, D] (padding ``K``) and their bins.
    """
    k = positions.shape[-2]
    s = positions.reshape(-1, 2)
    if graph.dtype == torch.bool:
        n, i, j = graph.reshape(-1, k, k).nonzero(as_tuple=True)
        row, col = n * k + i, n * k + j
        edge_bins = bins.reshape(-1, k, k)[n, i, j]
    else:
        flat = graph.reshape(-1)
        entries = (flat < k).nonzero().squeeze(-1)
        row = entries.div(graph.shape[-1], rounding_mode="floor")
        col = row.div(k, rounding_mode="floor") * k + flat.index_select(0, entries)
        edge_bins = bins.reshape(-1).index_select(0, entries)
    dx, dy = s[col, 0] - s[row, 0], s[col, 1] - s[row, 1]
    steps = range_steps((dx * dx + dy * dy).sqrt(), d_lim)
    width = num_bins + 1  # the padding bin P collects nothing: dense bins of visible pairs are < P
    out = torch.zeros(s.shape[0] * width, dtype=torch.float32, device=positions.device)
    out = out.scatter_reduce(0, row * width + edge_bins, steps.to(torch.float32), "amax").view(s.shape[0], width)
    return out[:, :num_bins].reshape(*positions.shape[:-1], num_bins)


def agent_ranges_of_offsets(relative: torch.Tensor, visible: torch.Tensor, bins: torch.Tensor, *, d_lim: float,
                            num_bins: int) -> torch.Tensor:
    """The ``agent_ranges`` block [*B, K, P] from measured offsets (noisy views): relative
    [*B, K, K, 2] (j seen from i), the visibility [*B, K, K] bool and bins [*B, K, K] they give."""
    x, y = relative[..., 0], relative[..., 1]
    steps = torch.where(visible, range_steps((x * x + y * y).sqrt(), d_lim), 0.0).to(torch.float32)
    out = torch.zeros(*bins.shape[:-1], num_bins + 1, dtype=torch.float32, device=relative.device)
    out = out.scatter_reduce(-1, torch.where(visible, bins, num_bins), steps, "amax")
    return out[..., :num_bins]


def previous_action(action: torch.Tensor, num_bins: int) -> torch.Tensor:
    """The ``previous_action`` block [*B, K, P] float32 of the actions [*B, K]."""
    return torch.nn.functional.one_hot(action, num_bins).to(torch.float32)


def make_blocks(names, *, positions: torch.Tensor, graph: torch.Tensor, bins: torch.Tensor,
                previous: torch.Tensor | None, d_lim: float, num_bins: int,
                relative: torch.Tensor | None = None) -> list[torch.Tensor]:
    """The blocks ``names`` (in that order), each [*B, K, P], of one view: the graph and bins
    in either layout, the previous actions [*B, K] (for ``previous_action``), and, for a
    noisy view, the measured offsets [*B, K, K, 2] the dense graph was made from."""
    made = []
    for name in names:
        if name == "previous_action":
            made.append(previous_action(previous, num_bins))
        elif relative is not None:
            made.append(agent_ranges_of_offsets(relative, graph, bins, d_lim=d_lim, num_bins=num_bins))
        else:
            made.append(agent_ranges(positions, graph, bins, d_lim=d_lim, num_bins=num_bins))
    return made
