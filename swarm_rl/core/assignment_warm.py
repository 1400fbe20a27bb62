"""Exact bottleneck assignment warm-started from the previous step's plan.

Targets do not move and agents move little per step, so the previous assignment and its
target prices (the assignment problem's dual) are almost right for the new costs. Both
halves of the cold solver (:mod:`swarm_rl.core.assignment`) are redone from them,
exactly:

1. The bottleneck ``tau*``. The largest cost ``t`` the previous assignment uses now is an
   upper bound. While ``t`` is above the lower bound (every agent and every target needs
   some pair), the pairs at ``t`` are dropped and the agents they free look for
   alternating paths through pairs ``< t`` (Berge): all found means a matching below ``t``
   exists and ``t`` drops to its largest pair; one missing proves ``t = tau*`` (with a
   perfect matching below ``t``, the free agent would have an augmenting path). The
   search is written out here because scipy's matchings cannot start from a given one:
   ``maximum_bipartite_matching`` rebuilds from scratch, where the repair reads only the
   agents its paths reach.
2. The least total cost among pairs ``<= tau*``: scipy's ``linear_sum_assignment`` on the
   costs reduced by the previous prices (``cost[i, j] - price[j]``, then minus each row's
   minimum). Subtracting a constant from a row or a column changes every assignment's
   total by the same amount, so the optimum is the same one; with near-right prices most
   reduced costs of the optimal pairs are about zero and the shortest augmenting paths are
   short (docs/benchmarks.md, labelled particle assignment).
   The prices are then refreshed by ``PRICE_SWEEPS`` Bellman-Ford sweeps of the dual
   (``price[j] = min_i cost[i, j] - (cost[i, a[i]] - price[a[i]])``), batched over swarms
   (``COLD_PRICE_SWEEPS`` after a cold solve).

Which assignment comes out: the bottleneck value is always the cold solver's (both pick
it with exact comparisons among the costs), and so is the least total cost (to rounding).
Where that least total is reached by one assignment only, which holds with probability 1 for agents
and targets at continuous positions (every seeded rollout tested), the assignment is the
cold solver's too. Where several assignments tie exactly (e.g. integer costs), scipy's
choice among them is an artefact of its augmentation order on the matrix it is given, not
a rule, so reproducing it would take the cold solve this module exists to avoid; the warm
solver then returns another member of the tied set.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment

from swarm_rl.core.assignment import bottleneck_assignment_numpy, checked_cost_shape

PRICE_SWEEPS = 4  # Bellman-Ford sweeps of the prices per step (a warm start only, any count is exact)
COLD_PRICE_SWEEPS = 64  # after a cold solve, whose prices start from zero


def is_permutation(assignment: np.ndarray) -> np.ndarray:
    """[B, K] int -> [B] bool: each row holds every index ``0..K-1`` exactly once."""
    b, k = assignment.shape
    inside = ((assignment >= 0) & (assignment < k)).all(-1)
    counts = np.zeros((b, k), dtype=np.int64)
    np.add.at(counts, (np.repeat(np.arange(b), k), np.clip(assignment, 0, k - 1).ravel()), 1)
    return inside & (counts == 1).all(-1)


def _augment(below: np.ndarray, row: int, assignment: np.ndarray, owner: np.ndarray) -> bool:
    """Breadth-first alternating path from the free ``row`` to a free target through the
    pairs of ``below`` [K, K] bool; applied to ``assignment``/``owner`` in place if found."""
    k = below.shape[1]
    seen = np.zeros(k, dtype=bool)
    parent = np.full(k, -1, dtype=np.int64)  # target -> the agent it was reached from
    frontier = np.array([row])
    while frontier.size:
        reach = below[frontier] & ~seen  # [F, K]
        new = reach.any(0).nonzero()[0]
        if not new.size:
            return False
        parent[new] = frontier[reach[:, new].argmax(0)]
        seen[new] = True
        free = new[owner[new] < 0]
        if free.size:
            target = int(free[0])
            while target >= 0:  # flip the path back to the source row
                agent = parent[target]
                previous = assignment[agent]
                assignment[agent], owner[target] = target, agent
                target = previous
            return True
        frontier = owner[new]
    return False


def threshold_descent(cost: np.ndarray, assignment: np.ndarray) -> float:
    """``tau*`` of one ``[K, K]`` cost, descending from the permutation ``assignment``."""
    k = cost.shape[0]
    agents = np.arange(k)
    lower = max(cost.min(1).max(), cost.min(0).max())
    assignment = assignment.copy()
    while True:
        chosen = cost[agents, assignment]
        top = chosen.max()
        if top <= lower:
            return float(top)
        trial = assignment.copy()
        dropped = (chosen >= top).nonzero()[0]
        trial[dropped] = -1
        owner = np.full(k, -1, dtype=np.int64)
        kept = trial >= 0
        owner[trial[kept]] = agents[kept]
        below = cost < top  # [K, K]
        if not all(_augment(below, int(r), trial, owner) for r in dropped):
            return float(top)
        assignment = trial


def refresh_prices(allowed: np.ndarray, assignment: np.ndarray, prices: np.ndarray, sweeps: int) -> np.ndarray:
    """Bellman-Ford sweeps of the target prices, batched: allowed [B, K, K] (``inf`` off
    the threshold graph), assignment [B, K], prices [B, K] -> prices [B, K], max 0."""
    held = np.take_along_axis(allowed, assignment[:, :, None], 2)[..., 0]  # [B, K]
    for _ in range(sweeps):
        profit = held - np.take_along_axis(prices, assignment, 1)  # [B, K] per agent
        lowered = np.minimum(prices, (allowed - profit[:, :, None]).min(1))
        if np.array_equal(lowered, prices):  # converged: the exact prices of this assignment
            break
        prices = lowered
    return prices - prices.max(-1, keepdims=True)


def warm_bottleneck_assignment_numpy(
    cost: np.ndarray, previous: np.ndarray, prices: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Batched warm solve: cost [B, K, K], previous assignment [B, K] and its prices [B, K]
    (any values: swarms whose ``previous`` is not a permutation, or whose prices are not
    finite, are solved cold) -> (assignment [B, K], prices [B, K])."""
    b, k, _ = cost.shape
    if k == 0:
        return np.zeros((b, 0), dtype=np.int64), np.zeros((b, 0))
    agents = np.arange(k)
    warm = is_permutation(previous) & np.isfinite(prices).all(-1)
    prices = np.where(warm[:, None], prices, 0.0)
    assignment = np.empty((b, k), dtype=np.int64)
    tau = np.empty(b)
    for s in range(b):
        if warm[s]:
            tau[s] = threshold_descent(cost[s], previous[s])
        else:
            assignment[s] = bottleneck_assignment_numpy(cost[s])
            tau[s] = cost[s, agents, assignment[s]].max()
    allowed = np.where(cost <= tau[:, None, None], cost, np.inf)  # [B, K, K]
    reduced = allowed - prices[:, None, :]
    reduced -= reduced.min(2, keepdims=True)
    for s in warm.nonzero()[0]:
        assignment[s] = linear_sum_assignment(reduced[s])[1]
    prices = refresh_prices(allowed, assignment, prices, PRICE_SWEEPS)
    cold = ~warm
    if cold.any():
        prices[cold] = refresh_prices(allowed[cold], assignment[cold], prices[cold], COLD_PRICE_SWEEPS)
    return assignment, prices


def warm_bottleneck_assignment(
    cost: torch.Tensor, previous: torch.Tensor, prices: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`bottleneck_assignment` warm-started from the previous step's plan
    (see the module's docstring): the same bottleneck and least total, and the
    same assignment wherever that least total is reached by one assignment only.

    Args:
        cost: [*B, K, K] (square: one target per agent).
        previous: [*B, K] int64, the assignment of the previous step; a swarm whose row is
            not a permutation (e.g. all ``-1`` after a reset) is solved cold.
        prices: [*B, K] target prices returned with ``previous`` (any finite values work).

    Returns:
        (assignment [*B, K] int64, prices [*B, K] float32) to pass to the next step.
    """
    k, m = checked_cost_shape(cost)
    if k != m:
        raise ValueError(f"warm_bottleneck_assignment needs a square cost, got {k} agents and {m} targets")
    batch = cost.shape[:-1]
    for name, value in (("previous", previous), ("prices", prices)):
        if tuple(value.shape) != tuple(batch):
            raise ValueError(f"{name} must have shape {list(batch)}, got {list(value.shape)}")
    flat = cost.detach().reshape(-1, k, k).cpu().double().numpy()
    out, new_prices = warm_bottleneck_assignment_numpy(
        flat, previous.reshape(-1, k).cpu().long().numpy(), prices.reshape(-1, k).cpu().double().numpy()
    )
    return (torch.from_numpy(out).reshape(batch).to(cost.device),
            torch.from_numpy(new_prices).float().reshape(batch).to(cost.device))
