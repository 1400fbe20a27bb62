"""Exactness of :func:`swarm_rl.core.assignment_warm.warm_bottleneck_assignment` against
the bottleneck oracle from any start (right, stale, wrong, none) and against the cold
solver, and the particle-assignment env's warm-started labels."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_rl import keys
from swarm_rl.tasks import make_env
from swarm_rl.core.geometry import relative_positions, safe_norm
from swarm_rl.core.assignment import bottleneck_assignment
from swarm_rl.core.assignment_warm import warm_bottleneck_assignment
from test_core_assignment import assert_optimal_assignment  # tests/test_core_assignment.py

# --------------------------------------------------------------------------------------
# Warm-started bottleneck assignment
# --------------------------------------------------------------------------------------
def _starts(cost: torch.Tensor, rng: np.random.Generator) -> dict[str, tuple[torch.Tensor, torch.Tensor]]:
    """Previous assignments and prices [*B, K] a warm start may be handed."""
    batch, k = cost.shape[:-2], cost.shape[-1]
    shuffled = torch.from_numpy(np.argsort(rng.random((*batch, k)), axis=-1))
    noise = torch.from_numpy(rng.normal(size=(*batch, k))).float()
    duplicated = shuffled.clone()
    duplicated[..., 0] = duplicated[..., -1]
    return {
        "right": (bottleneck_assignment(cost), torch.zeros(*batch, k)),
        "random permutation": (shuffled, noise),
        "not a permutation": (duplicated, noise),
        "none": (torch.full((*batch, k), -1), torch.zeros(*batch, k)),
        "out of range": (shuffled + k, noise),
        "nan prices": (shuffled, torch.full((*batch, k), float("nan"))),
    }


@pytest.mark.parametrize("k", [1, 2, 3, 5, 7])
def test_warm_bottleneck_is_optimal_from_any_start_with_ties(k):
    rng = np.random.default_rng(300 + k)
    costs = torch.from_numpy(rng.integers(0, 4, size=(9, k, k)).astype(np.float64))
    for name, (previous, prices) in _starts(costs, rng).items():
        out, new_prices = warm_bottleneck_assignment(costs, previous, prices)
        assert out.shape == (9, k) and new_prices.shape == (9, k), name
        assert torch.isfinite(new_prices).all(), name
        for cost, assignment in zip(costs.numpy(), out.numpy()):
            assert_optimal_assignment(cost, assignment)


@settings(max_examples=80, deadline=None)
@given(st.integers(1, 6).flatmap(lambda k: st.tuples(
    st.lists(st.lists(st.integers(0, 3), min_size=k, max_size=k), min_size=k, max_size=k),
    st.permutations(range(k)),
)))
def test_warm_bottleneck_random_ties_and_starts_match_oracle(case):
    cost, previous = np.asarray(case[0], dtype=np.float64), torch.tensor(case[1])
    out, _ = warm_bottleneck_assignment(torch.from_numpy(cost), previous, torch.zeros(len(previous)))
    assert_optimal_assignment(cost, out.numpy())


@pytest.mark.parametrize("k", [4, 7, 23])
def test_warm_bottleneck_equals_cold_from_any_start(k):
    # Continuous costs: the least-total bottleneck assignment is unique, so equal assignments.
    rng = np.random.default_rng(50 + k)
    costs = torch.from_numpy(rng.uniform(0, 5, size=(6, k, k)))
    cold = bottleneck_assignment(costs)
    for name, (previous, prices) in _starts(costs, rng).items():
        out, _ = warm_bottleneck_assignment(costs, previous, prices)
        assert torch.equal(out, cold), name


def test_warm_bottleneck_follows_moving_agents_like_the_cold_solver():
    # Fixed targets, agents drifting a little per step: the expert's use, chained plans.
    gen = torch.Generator().manual_seed(4)
    b, k = 3, 17
    targets = 3 * torch.rand(b, k, 2, generator=gen, dtype=torch.float64) + 2.0
    agents = 3 * torch.rand(b, k, 2, generator=gen, dtype=torch.float64)
    previous, prices = torch.full((b, k), -1), torch.zeros(b, k)
    for _ in range(25):
        cost = torch.cdist(agents, targets)
        previous, prices = warm_bottleneck_assignment(cost, previous, prices)
        assert torch.equal(previous, bottleneck_assignment(cost))
        agents = agents + 0.08 * torch.randn(b, k, 2, generator=gen, dtype=torch.float64)


def test_warm_bottleneck_batched_equals_per_swarm():
    rng = np.random.default_rng(12)
    costs = torch.from_numpy(rng.integers(0, 6, size=(3, 2, 5, 5)).astype(np.float64))
    previous = torch.from_numpy(np.argsort(rng.random((3, 2, 5)), axis=-1))
    prices = torch.from_numpy(rng.normal(size=(3, 2, 5))).float()
    out, new_prices = warm_bottleneck_assignment(costs, previous, prices)
    assert out.shape == (3, 2, 5) and new_prices.shape == (3, 2, 5)
    for i, j in itertools.product(range(3), range(2)):
        one, one_prices = warm_bottleneck_assignment(costs[i, j], previous[i, j], prices[i, j])
        assert torch.equal(out[i, j], one) and torch.equal(new_prices[i, j], one_prices)


def test_warm_bottleneck_without_a_plan_ignores_stale_prices():
    rng = np.random.default_rng(2)
    costs = torch.from_numpy(rng.uniform(0, 1, size=(4, 6, 6)))
    none = torch.full((4, 6), -1)
    fresh = warm_bottleneck_assignment(costs, none, torch.zeros(4, 6))
    stale = warm_bottleneck_assignment(costs, none, torch.from_numpy(rng.normal(size=(4, 6))).float())
    assert torch.equal(fresh[0], stale[0]) and torch.equal(fresh[1], stale[1])


@pytest.mark.parametrize(
    ("cost", "previous", "prices", "match"),
    [
        (torch.rand(2, 3, 4), torch.zeros(2, 3, dtype=torch.int64), torch.zeros(2, 3), "square"),
        (torch.rand(2, 3, 3), torch.zeros(2, 4, dtype=torch.int64), torch.zeros(2, 3), "previous"),
        (torch.rand(2, 3, 3), torch.zeros(2, 3, dtype=torch.int64), torch.zeros(3), "prices"),
        (torch.full((2, 3, 3), float("nan")), torch.zeros(2, 3, dtype=torch.int64), torch.zeros(2, 3), "NaN"),
    ],
)
def test_warm_bottleneck_bad_input_raises(cost, previous, prices, match):
    with pytest.raises(ValueError, match=match):
        warm_bottleneck_assignment(cost, previous, prices)


def _expert_cost(positions: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    """The distances the assignment expert assigns by, computed as it does."""
    return safe_norm(relative_positions(positions, targets))


def _cold_plan(td) -> torch.Tensor:
    return bottleneck_assignment(_expert_cost(td.get(keys.POSITIONS), td.get(keys.TARGETS)))


@pytest.mark.parametrize("k", [6, 40])
def test_env_expert_labels_equal_the_cold_expert_on_a_seeded_rollout(k):
    from swarm_rl.tasks.particle_assignment import assignment_expert

    env = make_env("particle_assignment", num_agents=k, batch_size=[3], seed=5, horizon=9)
    gen = torch.Generator().manual_seed(0)
    td = env.reset()
    for _ in range(20):  # through two partial resets (horizon 9), where plans start cold
        cold = assignment_expert(td.get(keys.POSITIONS), td.get(keys.TARGETS), env.action_centres)
        assert torch.equal(td.get(keys.EXPERT_ACTION), cold)
        assert torch.equal(td.get(keys.EXPERT_TARGET), _cold_plan(td))
        td.set(keys.ACTION, torch.randint(env.num_bins, (3, k), generator=gen))
        _, td = env.step_and_maybe_reset(td)


def test_env_reset_rows_start_their_plan_cold():
    env = make_env("particle_assignment", num_agents=5, batch_size=[4], seed=1)
    td = env.reset()
    for _ in range(3):
        td.set(keys.ACTION, torch.randint(env.num_bins, (4, 5)))
        td = env.step(td)["next"]
    reset = torch.tensor([True, False, True, False])
    td.set(keys.RESET, reset.unsqueeze(-1))
    out = env.reset(td)
    positions, targets = out.get(keys.POSITIONS)[reset], out.get(keys.TARGETS)[reset]
    fresh, fresh_prices = warm_bottleneck_assignment(
        _expert_cost(positions, targets), torch.full((2, 5), -1), torch.zeros(2, 5))
    assert torch.equal(out.get(keys.EXPERT_TARGET)[reset], fresh)
    assert torch.equal(out.get(keys.EXPERT_PRICES)[reset], fresh_prices)
    assert torch.equal(out.get(keys.EXPERT_TARGET)[~reset], td.get(keys.EXPERT_TARGET)[~reset])


def test_env_without_labels_carries_no_plan():
    env = make_env("particle_assignment", num_agents=3, batch_size=[2], seed=0, expert_labels=False)
    td = env.reset()
    assert keys.EXPERT_TARGET not in td.keys(True) and keys.EXPERT_PRICES not in td.keys(True)
    assert keys.EXPERT_TARGET not in env.observation_spec.keys(True)
