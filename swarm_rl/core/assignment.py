"""Exact bottleneck (minimax) assignment with a least-total-cost tie-break.

``tau*`` = the smallest threshold under which a complete matching of agents to targets
exists (binary search over the distinct costs, each feasibility test a 0/1 assignment); among the
assignments that use only costs ``<= tau*``, the Hungarian method picks the one with the
least total cost.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment


def _has_complete_matching(allowed: np.ndarray) -> bool:
    """A matching that uses only allowed pairs exists iff the 0/1 assignment costs 0."""
    forbidden = ~allowed
    rows, cols = linear_sum_assignment(forbidden)
    return not forbidden[rows, cols].any()


def bottleneck_assignment_numpy(cost: np.ndarray) -> np.ndarray:
    """One ``[K, M]`` cost matrix (``K <= M``) -> target index of each agent, ``[K]``."""
    values = np.unique(cost)
    lower_bound = cost.min(axis=1).max()  # every agent needs some target
    if cost.shape[0] == cost.shape[1]:
        lower_bound = max(lower_bound, cost.min(axis=0).max())  # every target is needed
    lo, hi = int(np.searchsorted(values, lower_bound)), len(values) - 1
    if _has_complete_matching(cost <= values[lo]):  # the usual case: the bound is tight
        hi = lo
    while lo < hi:
        mid = (lo + hi) // 2
        if _has_complete_matching(cost <= values[mid]):
            hi = mid
        else:
            lo = mid + 1
    restricted = np.where(cost <= values[lo], cost, np.inf)
    rows, cols = linear_sum_assignment(restricted)
    assignment = np.empty(cost.shape[0], dtype=np.int64)
    assignment[rows] = cols
    return assignment


def checked_cost_shape(cost: torch.Tensor) -> tuple[int, int]:
    """(K, M) of a finite [*B, K, M] cost with K <= M; a ValueError naming the problem otherwise."""
    if cost.ndim < 2:
        raise ValueError(f"cost must have shape [..., K, M], got {tuple(cost.shape)}")
    k, m = cost.shape[-2:]
    if k > m:
        raise ValueError(f"cost has more agents ({k}) than targets ({m})")
    if not torch.isfinite(cost).all():
        raise ValueError("cost contains NaN or inf")
    return k, m


def bottleneck_assignment(cost: torch.Tensor) -> torch.Tensor:
    """Minimax assignment of agents to targets, batched over leading dimensions.

    Args:
        cost: [*B, K, M] with ``K <= M`` (for example agent-target distances).

    Returns:
        [*B, K] int64, the target of each agent; targets are distinct within a set.
    """
    k, m = checked_cost_shape(cost)
    flat = cost.detach().reshape(-1, k, m).cpu().double().numpy()
    out = np.stack([bottleneck_assignment_numpy(c) for c in flat]) if k else np.zeros((len(flat), 0))
    return torch.from_numpy(out).long().reshape(cost.shape[:-1]).to(cost.device)

