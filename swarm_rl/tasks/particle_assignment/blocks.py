"""Particle assignment's own optional observation blocks (``observe``), each ``P`` wide.

The task's counts say in which bins the covered and the uncovered targets lie, not how far
they are or who holds them, so an agent cannot tell a target it could cover in one step
from one across its sight, nor whether leaving its place uncovers a target. The blocks add
both, from what the agent senses (the targets and neighbours within ``d_lim``):

- ``target_ranges``: per bin, how far the nearest uncovered target in it is, in steps of
  ``d_lim / RANGE_STEPS`` rounded up (``1 .. RANGE_STEPS``; ``0``: none in the bin);
- ``kept_targets``: per bin, the targets in it that the agent *keeps*: it covers them (is
  closer than ``eps``) and no other agent is closer. An agent that keeps none can leave
  without uncovering anything. Every agent that could be closer is within ``2 eps`` of the
  agent, so within its sight where ``2 eps <= d_lim`` (the defaults).
"""

from __future__ import annotations

import torch

from swarm_rl.core.blocks import RANGE_STEPS, range_steps
from swarm_rl.core.cells import Pairs, cover_counts, within
from swarm_rl.core.geometry import edge_bins_and_counts

#: name -> the factor a network multiplies the block by
TARGET_BLOCKS = {"target_ranges": 1.0 / RANGE_STEPS, "kept_targets": 1.0}


def target_blocks(pairs: Pairs, *, num_agents: int, num_targets: int, eps: float, d_lim: float, r_in: float,
                  num_sectors: int) -> dict[str, torch.Tensor]:
    """Both blocks from the agent-target pairs within ``max(d_lim, eps)`` (flat rows: agents,
    ``num_agents`` in all; cols: targets) -> {name: [num_agents, P] float32}."""
    p = 1 + num_sectors
    covers = pairs.sq < eps * eps
    uncovered = cover_counts(pairs, eps, num_targets) == 0  # [num_targets]
    seen = within(pairs, d_lim)
    bins, _ = edge_bins_and_counts(seen.dx, seen.dy, seen.row, seen.col, num_rows=num_agents, r_in=r_in,
                                   num_sectors=num_sectors)
    slot = seen.row * p + bins  # [E'] the (agent, bin) of every seen pair
    free = uncovered.index_select(0, seen.col)
    steps = range_steps(seen.sq.sqrt(), d_lim)
    nearest = torch.full((num_agents * p,), RANGE_STEPS + 1, dtype=torch.float32, device=steps.device)
    nearest = nearest.scatter_reduce(0, slot[free], steps[free], "amin")
    ranges = torch.where(nearest > RANGE_STEPS, 0.0, nearest)
    seen_covers = seen.sq < eps * eps  # an agent keeps only targets it sees
    closest = torch.full((num_targets,), torch.inf, dtype=seen.sq.dtype, device=steps.device)
    closest = closest.scatter_reduce(0, pairs.col[covers], pairs.sq[covers], "amin")
    keeps = seen_covers & (seen.sq == closest.index_select(0, seen.col))
    kept = torch.bincount(slot[keeps], minlength=num_agents * p).to(torch.float32)
    return {"target_ranges": ranges.view(num_agents, p), "kept_targets": kept.view(num_agents, p)}
