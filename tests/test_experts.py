"""Exactness of the centralized experts' building blocks against brute-force oracles.

* :func:`swarm_rl.core.sec.smallest_enclosing_circle` against the smallest of all
  diameter (2-point) and circumcircle (3-point) candidates that enclose every point.
* :func:`swarm_rl.core.assignment.bottleneck_assignment` against enumeration of every
  permutation (or injection, K < M): minimal bottleneck, then least total cost.
* :func:`swarm_rl.core.assignment_warm.warm_bottleneck_assignment` against the same
  oracle from any start (right, stale, wrong, none), and against the cold solver.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import torch
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from swarm_rl import keys
from swarm_rl.tasks import make_env
from swarm_rl.core.geometry import relative_positions, safe_norm
from swarm_rl.core.assignment import bottleneck_assignment
from swarm_rl.core.assignment_warm import warm_bottleneck_assignment
from swarm_rl.core.sec import smallest_enclosing_circle

RTOL = 1e-6


# --------------------------------------------------------------------------------------
# Smallest enclosing circle: brute-force oracle (float64, plain Python loops)
# --------------------------------------------------------------------------------------
def _encloses(centre, radius, points) -> bool:
    tol = radius * 1e-9 + 1e-300
    return all(math.dist(centre, p) <= radius + tol for p in points)


def sec_oracle(points) -> tuple[tuple[float, float], float]:
    """Smallest circle among all enclosing diameter circles and circumcircles."""
    pts = [(float(x), float(y)) for x, y in points]
    if len(pts) == 1:
        return pts[0], 0.0
    best = None
    for a, b in itertools.combinations(pts, 2):
        centre = ((a[0] + b[0]) / 2, (a[1] + b[1]) / 2)
        radius = max(math.dist(centre, a), math.dist(centre, b))
        if _encloses(centre, radius, pts) and (best is None or radius < best[1]):
            best = (centre, radius)
    for a, b, c in itertools.combinations(pts, 3):
        bx, by, cx, cy = b[0] - a[0], b[1] - a[1], c[0] - a[0], c[1] - a[1]
        det = 2 * (bx * cy - by * cx)
        if det == 0:
            continue  # collinear or repeated: no circumcircle
        bb, cc = bx * bx + by * by, cx * cx + cy * cy
        centre = (a[0] + (cy * bb - by * cc) / det, a[1] + (bx * cc - cx * bb) / det)
        radius = max(math.dist(centre, a), math.dist(centre, b), math.dist(centre, c))
        if _encloses(centre, radius, pts) and (best is None or radius < best[1]):
            best = (centre, radius)
    assert best is not None
    return best


def assert_matches_oracle(points, centre, radius, mask=None):
    """``centre``/``radius`` of one set: oracle radius (1e-6 relative) and containment."""
    pts = np.asarray(points, dtype=np.float64)
    if mask is not None:
        pts = pts[np.asarray(mask, dtype=bool)]
    _, expected = sec_oracle(pts)
    radius = float(radius)
    assert radius == pytest.approx(expected, rel=RTOL, abs=1e-12)
    distances = np.linalg.norm(pts - np.asarray(centre, dtype=np.float64), axis=-1)
    assert distances.max() <= radius * (1 + RTOL) + 1e-9


def _sec64(points, mask=None):
    t = torch.as_tensor(np.asarray(points), dtype=torch.float64)
    m = None if mask is None else torch.as_tensor(np.asarray(mask), dtype=torch.bool)
    return smallest_enclosing_circle(t, m)


# --------------------------------------------------------------------------------------
# SEC: random sets via hypothesis
# --------------------------------------------------------------------------------------
_coord = st.floats(-10, 10, allow_nan=False, allow_infinity=False, allow_subnormal=False)
_grid = st.integers(-6, 6).map(lambda v: v / 2)  # coarse grid: duplicates, collinear, cocircular


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(_coord, _coord), min_size=1, max_size=9))
def test_sec_random_float_sets_match_oracle(points):
    pts = np.asarray(points, dtype=np.float64)
    spread = np.ptp(pts, axis=0).max()
    assume(spread == 0 or spread >= 1e-100)  # squared distances would underflow
    centre, radius = _sec64(pts)
    assert centre.shape == (2,) and radius.shape == ()
    assert_matches_oracle(pts, centre, radius)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(_grid, _grid), min_size=1, max_size=9))
def test_sec_random_grid_sets_match_oracle(points):
    centre, radius = _sec64(points)
    assert_matches_oracle(points, centre, radius)


@settings(max_examples=150, deadline=None)
@given(
    st.lists(st.tuples(_grid, _grid), min_size=1, max_size=9),
    st.sampled_from([1e-9, 1e-6, 1e-4, 1e-2, 1e3, 1e6]),
    st.tuples(_coord, _coord),
)
def test_sec_is_scale_and_translation_invariant(points, scale, shift):
    """Exact at every scale: the tolerances must be relative to the set's extent."""
    pts = np.asarray(points, dtype=np.float64) * scale
    centre, radius = _sec64(pts)
    _, expected = sec_oracle(pts)
    assert radius.item() == pytest.approx(expected, rel=RTOL, abs=0)
    distances = np.linalg.norm(pts - centre.numpy(), axis=-1)
    assert distances.max() <= radius.item() * (1 + RTOL)
    # Translating the set by a shift of size ~1 moves the centre by the shift, radius unchanged.
    if scale >= 1e-2:
        moved_centre, moved_radius = _sec64(pts + np.asarray(shift))
        assert moved_radius.item() == pytest.approx(radius.item(), rel=1e-6, abs=1e-9)
        assert moved_centre.numpy() == pytest.approx(centre.numpy() + np.asarray(shift), abs=1e-9 * (1 + scale))


@settings(max_examples=100, deadline=None)
@given(
    st.lists(st.tuples(_coord, _coord), min_size=9, max_size=9),
    st.lists(st.booleans(), min_size=9, max_size=9),
)
def test_sec_random_masked_sets_match_oracle_of_present_points(points, mask):
    assume(any(mask))
    pts = np.asarray(points, dtype=np.float64)
    present = pts[np.asarray(mask)]
    spread = np.ptp(present, axis=0).max()
    assume(spread == 0 or spread >= 1e-100)
    centre, radius = _sec64(pts, mask)
    assert_matches_oracle(pts, centre, radius, mask=mask)


def test_sec_batched_random_sets_match_oracle_per_set():
    gen = torch.Generator().manual_seed(0)
    points = torch.randn(5, 4, 7, 2, generator=gen, dtype=torch.float64) * 3
    centre, radius = smallest_enclosing_circle(points)
    assert centre.shape == (5, 4, 2) and radius.shape == (5, 4)
    for idx in itertools.product(range(5), range(4)):
        assert_matches_oracle(points[idx].numpy(), centre[idx], radius[idx])


# --------------------------------------------------------------------------------------
# SEC: explicit cases
# --------------------------------------------------------------------------------------
def test_sec_collinear_points():
    points = [[0.0, 0.0], [1.0, 1.0], [3.0, 3.0], [-1.0, -1.0], [2.0, 2.0]]
    centre, radius = _sec64(points)
    assert torch.allclose(centre, torch.tensor([1.0, 1.0], dtype=torch.float64))
    assert radius.item() == pytest.approx(2 * math.sqrt(2), rel=1e-12)
    assert_matches_oracle(points, centre, radius)


def test_sec_collinear_horizontal_points_with_interior_first():
    points = [[0.5, 2.0], [-3.0, 2.0], [4.0, 2.0], [1.0, 2.0]]
    centre, radius = _sec64(points)
    assert centre.tolist() == pytest.approx([0.5, 2.0])
    assert radius.item() == pytest.approx(3.5)


def test_sec_duplicate_points():
    points = [[1.0, 2.0], [1.0, 2.0], [4.0, 6.0], [4.0, 6.0], [1.0, 2.0], [2.0, 4.0]]
    centre, radius = _sec64(points)
    assert centre.tolist() == pytest.approx([2.5, 4.0])
    assert radius.item() == pytest.approx(2.5)
    assert_matches_oracle(points, centre, radius)


def test_sec_all_points_identical_has_zero_radius():
    points = [[-1.5, 0.25]] * 6
    centre, radius = _sec64(points)
    assert centre.tolist() == [-1.5, 0.25]
    assert radius.item() == 0.0


def test_sec_one_point():
    centre, radius = _sec64([[3.0, -7.0]])
    assert centre.tolist() == [3.0, -7.0]
    assert radius.item() == 0.0


def test_sec_two_points():
    centre, radius = _sec64([[1.0, 1.0], [4.0, 5.0]])
    assert centre.tolist() == pytest.approx([2.5, 3.0])
    assert radius.item() == pytest.approx(2.5)


def test_sec_acute_triangle_is_circumcircle():
    # Equilateral triangle of circumradius 2 around (1, -1).
    angles = np.array([0.3, 0.3 + 2 * np.pi / 3, 0.3 + 4 * np.pi / 3])
    points = np.stack([1 + 2 * np.cos(angles), -1 + 2 * np.sin(angles)], axis=-1)
    centre, radius = _sec64(points)
    assert centre.tolist() == pytest.approx([1.0, -1.0], abs=1e-12)
    assert radius.item() == pytest.approx(2.0, rel=1e-12)


def test_sec_obtuse_triangle_is_diameter_circle():
    points = [[0.0, 0.0], [10.0, 0.0], [5.0, 1.0]]
    centre, radius = _sec64(points)
    assert centre.tolist() == pytest.approx([5.0, 0.0])
    assert radius.item() == pytest.approx(5.0)


def test_sec_cocircular_points():
    angles = np.linspace(0, 2 * np.pi, 9)[:-1]  # 8 points on a circle of radius 3
    points = np.stack([3 * np.cos(angles) - 2, 3 * np.sin(angles) + 5], axis=-1)
    centre, radius = _sec64(points)
    assert centre.tolist() == pytest.approx([-2.0, 5.0], abs=1e-12)
    assert radius.item() == pytest.approx(3.0, rel=1e-12)


def test_sec_mask_equals_sec_of_present_points():
    points = torch.tensor(
        [[0.0, 0.0], [100.0, 100.0], [2.0, 0.0], [-50.0, 3.0], [1.0, 0.5]], dtype=torch.float64
    )
    mask = torch.tensor([True, False, True, False, True])
    centre, radius = smallest_enclosing_circle(points, mask)
    ref_centre, ref_radius = smallest_enclosing_circle(points[mask])
    assert centre.tolist() == pytest.approx([1.0, 0.0])
    assert radius.item() == pytest.approx(1.0)
    assert torch.allclose(centre, ref_centre) and torch.allclose(radius, ref_radius)


def test_sec_mask_single_present_point():
    points = torch.tensor([[5.0, 5.0], [-1.0, 2.0], [9.0, -9.0]], dtype=torch.float64)
    mask = torch.tensor([False, True, False])
    centre, radius = smallest_enclosing_circle(points, mask)
    assert centre.tolist() == [-1.0, 2.0]
    assert radius.item() == 0.0


def test_sec_batched_mask_per_set():
    gen = torch.Generator().manual_seed(1)
    points = torch.randn(3, 2, 6, 2, generator=gen, dtype=torch.float64)
    mask = torch.rand(3, 2, 6, generator=gen) < 0.6
    mask[..., 2] = True  # every set has a present point
    centre, radius = smallest_enclosing_circle(points, mask)
    assert centre.shape == (3, 2, 2) and radius.shape == (3, 2)
    for idx in itertools.product(range(3), range(2)):
        assert_matches_oracle(points[idx].numpy(), centre[idx], radius[idx], mask=mask[idx].numpy())


def test_sec_leading_batch_dims_shape_and_values():
    gen = torch.Generator().manual_seed(2)
    points = torch.rand(3, 2, 5, 2, generator=gen, dtype=torch.float64)
    centre, radius = smallest_enclosing_circle(points)
    assert centre.shape == (3, 2, 2)
    assert radius.shape == (3, 2)
    flat_c, flat_r = smallest_enclosing_circle(points.reshape(6, 5, 2))
    assert torch.allclose(centre.reshape(6, 2), flat_c) and torch.allclose(radius.reshape(6), flat_r)
    for i in range(3):
        for j in range(2):
            c, r = smallest_enclosing_circle(points[i, j])
            assert torch.allclose(centre[i, j], c) and torch.allclose(radius[i, j], r)


def test_sec_unbatched_shape():
    centre, radius = smallest_enclosing_circle(torch.rand(4, 2))
    assert centre.shape == (2,) and radius.shape == ()


def test_sec_float32_in_float32_out():
    points = torch.tensor([[0.0, 0.0], [3.0, 0.0], [0.0, 4.0], [1.0, 1.0]], dtype=torch.float32)
    centre, radius = smallest_enclosing_circle(points)
    assert centre.dtype == torch.float32 and radius.dtype == torch.float32
    assert centre.tolist() == pytest.approx([1.5, 2.0], rel=1e-6)
    assert radius.item() == pytest.approx(2.5, rel=1e-6)


def test_sec_float64_in_float64_out():
    centre, radius = smallest_enclosing_circle(torch.rand(3, 5, 2, dtype=torch.float64))
    assert centre.dtype == torch.float64 and radius.dtype == torch.float64


@pytest.mark.parametrize(
    "points, expected",
    [
        ([[0.0, 0.0], [1e-7, 0.0]], 0.5e-7),
        ([[0.0, 0.0], [1e-8, 0.0], [0.0, 1e-8]], math.sqrt(2) * 0.5e-8),
        ([[0.0, 0.0], [2e-4, 0.0], [-2e-9, 0.0]], 1.00001e-4),
    ],
)
def test_sec_small_scale_sets_are_exact(points, expected):
    # Regression: an absolute tolerance (1e-12 on squared distances) once collapsed such
    # sets to radius 0, or accepted points outside the circle.
    centre, radius = _sec64(points)
    assert radius.item() == pytest.approx(expected, rel=RTOL)
    distances = np.linalg.norm(np.asarray(points) - centre.numpy(), axis=-1)
    assert distances.max() <= radius.item() * (1 + RTOL)


# --------------------------------------------------------------------------------------
# SEC: errors
# --------------------------------------------------------------------------------------
def test_sec_nan_raises():
    points = torch.tensor([[0.0, 0.0], [float("nan"), 1.0], [2.0, 2.0]])
    with pytest.raises(ValueError):
        smallest_enclosing_circle(points)


def test_sec_inf_raises():
    points = torch.tensor([[0.0, 0.0], [float("inf"), 1.0]])
    with pytest.raises(ValueError):
        smallest_enclosing_circle(points)


@pytest.mark.parametrize("shape", [(4, 3), (2, 5, 1), (6,)])
def test_sec_wrong_last_dim_raises(shape):
    with pytest.raises(ValueError):
        smallest_enclosing_circle(torch.zeros(shape))


def test_sec_mask_with_empty_set_raises():
    points = torch.rand(3, 4, 2)
    mask = torch.ones(3, 4, dtype=torch.bool)
    mask[1] = False
    with pytest.raises(ValueError):
        smallest_enclosing_circle(points, mask)


# --------------------------------------------------------------------------------------
# SEC: gradient of the centre
# --------------------------------------------------------------------------------------
def _centre_grad(points: torch.Tensor, mask=None) -> torch.Tensor:
    points = points.clone().requires_grad_()
    centre, _ = smallest_enclosing_circle(points, mask)
    centre.sum().backward()
    assert points.grad is not None
    return points.grad


def _assert_translation_gradient(grad: torch.Tensor):
    """centre(p + t) = centre(p) + t, so d(sum of centre)/dp summed over points is 1 per axis."""
    assert torch.isfinite(grad).all()
    assert torch.allclose(grad.sum(-2), torch.ones_like(grad.sum(-2)), atol=1e-6)


def test_sec_centre_gradient_two_points_is_half():
    grad = _centre_grad(torch.tensor([[0.0, 1.0], [2.0, 3.0]], dtype=torch.float64))
    assert torch.allclose(grad, torch.full((2, 2), 0.5, dtype=torch.float64))


def test_sec_centre_gradient_random_batch():
    gen = torch.Generator().manual_seed(3)
    points = torch.randn(4, 3, 6, 2, generator=gen, dtype=torch.float64)
    grad = _centre_grad(points)
    assert grad.shape == points.shape
    _assert_translation_gradient(grad)


def test_sec_centre_gradient_matches_finite_differences():
    points = torch.tensor([[0.0, 0.0], [3.0, 0.2], [1.0, 2.5], [1.2, 1.0]], dtype=torch.float64)
    grad = _centre_grad(points)
    h = 1e-6
    numeric = torch.zeros_like(points)
    for i in range(points.shape[0]):
        for d in range(2):
            plus, minus = points.clone(), points.clone()
            plus[i, d] += h
            minus[i, d] -= h
            numeric[i, d] = (
                smallest_enclosing_circle(plus)[0].sum() - smallest_enclosing_circle(minus)[0].sum()
            ) / (2 * h)
    assert torch.allclose(grad, numeric, atol=1e-5)
    assert grad[3].abs().max() == 0  # an interior point does not move the circle


@pytest.mark.parametrize(
    "points",
    [
        [[1.0, 1.0], [1.0, 1.0]],
        [[1.0, 1.0], [1.0, 1.0], [1.0, 1.0], [1.0, 1.0]],
        [[0.0, 0.0], [0.0, 0.0], [2.0, 0.0], [2.0, 0.0]],
        [[0.0, 0.0], [0.0, 0.0], [3.0, 0.0], [0.0, 4.0], [0.0, 4.0]],
        [[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [2.0, 2.0]],
        [[5.0, -2.0]],
    ],
)
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_sec_centre_gradient_finite_with_coincident_points(points, dtype):
    grad = _centre_grad(torch.tensor(points, dtype=dtype))
    _assert_translation_gradient(grad)


def test_sec_same_circle_with_and_without_grad():
    gen = torch.Generator().manual_seed(6)
    points = torch.randn(8, 6, 2, generator=gen, dtype=torch.float64)
    points[:4, 3] = points[:4, 0]  # some coincident points
    mask = torch.rand(8, 6, generator=gen) < 0.7
    mask[:, 1] = True
    plain_c, plain_r = smallest_enclosing_circle(points, mask)
    grad_c, grad_r = smallest_enclosing_circle(points.clone().requires_grad_(), mask)
    assert torch.allclose(grad_c.detach(), plain_c, rtol=1e-12, atol=1e-12)
    assert torch.allclose(grad_r.detach(), plain_r, rtol=1e-12, atol=1e-12)


def test_sec_centre_gradient_zero_for_masked_points():
    points = torch.tensor([[0.0, 0.0], [9.0, 9.0], [2.0, 0.0], [2.0, 0.0]], dtype=torch.float64)
    mask = torch.tensor([True, False, True, True])
    grad = _centre_grad(points, mask)
    assert grad[1].abs().max() == 0
    _assert_translation_gradient(grad)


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
    from swarm_rl.experts.laws import assignment_expert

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
