"""Exactness of :func:`swarm_rl.core.sec.smallest_enclosing_circle` against a brute-force
oracle: the smallest of all diameter (2-point) and circumcircle (3-point) candidates that
enclose every point; its errors and the gradient of its centre."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import torch
from hypothesis import assume, given, settings
from hypothesis import strategies as st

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
