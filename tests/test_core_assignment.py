"""Exactness of :func:`swarm_rl.core.assignment.bottleneck_assignment` against enumeration
of every permutation (or injection, K < M): minimal bottleneck, then least total cost."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch

from swarm_rl.core.assignment import bottleneck_assignment

# --------------------------------------------------------------------------------------
# Bottleneck assignment: brute-force oracle
# --------------------------------------------------------------------------------------
def bottleneck_oracle(cost: np.ndarray) -> tuple[float, float]:
    """(minimal max cost, least total cost among the bottleneck-optimal injections)."""
    k, m = cost.shape
    perms = np.array(list(itertools.permutations(range(m), k)), dtype=np.int64).reshape(-1, k)
    chosen = cost[np.arange(k), perms]  # [P, K]
    worst = chosen.max(-1)
    bottleneck = worst.min()
    total = chosen.sum(-1)[worst == bottleneck].min()
    return float(bottleneck), float(total)


def assert_optimal_assignment(cost: np.ndarray, assignment: np.ndarray):
    k, m = cost.shape
    assert assignment.shape == (k,)
    assert ((assignment >= 0) & (assignment < m)).all()
    assert len(set(assignment.tolist())) == k  # distinct targets
    chosen = cost[np.arange(k), assignment]
    bottleneck, total = bottleneck_oracle(cost)
    assert chosen.max() == pytest.approx(bottleneck, rel=1e-12, abs=1e-12)
    assert chosen.sum() == pytest.approx(total, rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("k", [1, 2, 3, 4, 5, 6, 7])
def test_bottleneck_square_integer_costs_with_ties(k):
    rng = np.random.default_rng(100 + k)
    trials = 40 if k < 7 else 12
    costs = rng.integers(0, 5, size=(trials, k, k)).astype(np.float64)
    out = bottleneck_assignment(torch.from_numpy(costs))
    assert out.dtype == torch.int64 and out.shape == (trials, k)
    for cost, assignment in zip(costs, out.numpy()):
        assert sorted(assignment.tolist()) == list(range(k))  # a permutation
        assert_optimal_assignment(cost, assignment)


@pytest.mark.parametrize("k", [2, 4, 6])
def test_bottleneck_square_continuous_costs(k):
    rng = np.random.default_rng(7 + k)
    costs = rng.uniform(0, 10, size=(20, k, k))
    out = bottleneck_assignment(torch.from_numpy(costs)).numpy()
    for cost, assignment in zip(costs, out):
        assert_optimal_assignment(cost, assignment)


def test_bottleneck_differs_from_least_total_cost():
    # Least total is [0, 1] (0 + 4 = 4, bottleneck 4); minimax is [1, 0] (3 + 3, bottleneck 3).
    cost = torch.tensor([[0.0, 3.0], [3.0, 4.0]])
    assert bottleneck_assignment(cost).tolist() == [1, 0]


def test_bottleneck_tie_break_prefers_least_total():
    # Bottleneck 2 is reached by [0, 1] (total 4) and by [1, 0] (total 3).
    cost = torch.tensor([[2.0, 1.0], [2.0, 2.0]])
    assert bottleneck_assignment(cost).tolist() == [1, 0]


@pytest.mark.parametrize("k, m", [(1, 4), (2, 5), (3, 4), (4, 7), (5, 6)])
def test_bottleneck_rectangular_integer_costs(k, m):
    rng = np.random.default_rng(10 * k + m)
    costs = rng.integers(0, 5, size=(25, k, m)).astype(np.float64)
    out = bottleneck_assignment(torch.from_numpy(costs))
    assert out.shape == (25, k)
    for cost, assignment in zip(costs, out.numpy()):
        assert_optimal_assignment(cost, assignment)


def test_bottleneck_rectangular_continuous_costs():
    rng = np.random.default_rng(5)
    costs = rng.uniform(0, 1, size=(20, 3, 6))
    for cost, assignment in zip(costs, bottleneck_assignment(torch.from_numpy(costs)).numpy()):
        assert_optimal_assignment(cost, assignment)


def test_bottleneck_rectangular_uses_spare_target():
    # Agent 1's only cheap target is 2; agent 0 must not take it.
    cost = torch.tensor([[1.0, 5.0, 0.0, 7.0], [9.0, 9.0, 1.0, 9.0]])
    assert bottleneck_assignment(cost).tolist() == [0, 2]


def test_bottleneck_batched_leading_dims():
    rng = np.random.default_rng(11)
    costs = rng.integers(0, 5, size=(3, 2, 4, 5)).astype(np.float64)
    out = bottleneck_assignment(torch.from_numpy(costs))
    assert out.shape == (3, 2, 4) and out.dtype == torch.int64
    for i, j in itertools.product(range(3), range(2)):
        assert_optimal_assignment(costs[i, j], out[i, j].numpy())
        assert torch.equal(out[i, j], bottleneck_assignment(torch.from_numpy(costs[i, j])))


def test_bottleneck_float32_and_unbatched():
    cost = torch.tensor([[4.0, 1.0, 3.0], [2.0, 0.0, 5.0], [3.0, 2.0, 2.0]], dtype=torch.float32)
    out = bottleneck_assignment(cost)
    assert out.shape == (3,) and out.dtype == torch.int64
    assert_optimal_assignment(cost.double().numpy(), out.numpy())


def test_bottleneck_k_equals_one():
    cost = torch.tensor([[[3.0, 1.0, 2.0, 5.0]], [[0.5, 0.7, 0.1, 0.2]]])
    out = bottleneck_assignment(cost)
    assert out.shape == (2, 1)
    assert out.tolist() == [[1], [2]]


def test_bottleneck_nan_raises():
    cost = torch.tensor([[1.0, float("nan")], [0.0, 2.0]])
    with pytest.raises(ValueError):
        bottleneck_assignment(cost)


def test_bottleneck_more_agents_than_targets_raises():
    with pytest.raises(ValueError):
        bottleneck_assignment(torch.rand(2, 4, 3))
