import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_rl.core.geometry import (
    action_centres,
    bin_counts,
    diameter,
    farthest_pair,
    is_connected,
    masked_bins,
    nearest_action,
    radial_bins,
    relative_positions,
    safe_norm,
    squared_norm,
    visibility,
    visible_bins,
)

B, K, S = 3, 5, 8
P = S + 1
GEOMETRY = {"d_lim": 1.0, "r_in": 0.2, "num_sectors": S}


def _positions(seed: int, scale: float, shape=(B, K)) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    return scale * torch.rand(*shape, 2, generator=gen)


def _dense_oracle(origins, points, *, d_lim, r_in, num_sectors, exclude_self):
    rel = relative_positions(origins, points)
    visible = visibility(squared_norm(rel), d_lim, exclude_self=exclude_self)
    return visible, masked_bins(radial_bins(rel, r_in=r_in, num_sectors=num_sectors), visible, num_sectors + 1)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), scale=st.floats(0.0, 4.0))
def test_adjacency_is_symmetric_without_self_loops(seed, scale):
    view = visible_bins(_positions(seed, scale), **GEOMETRY)
    assert torch.equal(view.visible, view.visible.transpose(-1, -2))
    assert not view.visible.diagonal(dim1=-2, dim2=-1).any()


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), scale=st.floats(0.0, 4.0))
def test_bins_sum_to_degree(seed, scale):
    view = visible_bins(_positions(seed, scale), **GEOMETRY)
    assert view.counts.shape == (B, K, P)
    assert torch.equal(view.counts.sum(-1), view.visible.sum(-1).float())
    assert torch.equal(view.bins == P, ~view.visible)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), scale=st.floats(0.0, 4.0), sectors=st.integers(1, 12))
def test_edge_list_binning_matches_dense_definition(seed, scale, sectors):
    origins = _positions(seed, scale)
    points = _positions(seed + 1, scale, shape=(B, K + 2))
    geometry = {"d_lim": 1.0, "r_in": 0.3, "num_sectors": sectors}
    for pts, exclude in ((None, True), (points, False)):
        view = visible_bins(origins, pts, **geometry)
        visible, bins = _dense_oracle(origins, pts, **geometry, exclude_self=exclude)
        assert torch.equal(view.visible, visible)
        assert torch.equal(view.bins, bins)
        assert torch.equal(view.counts, bin_counts(bins, sectors + 1))


def test_grouped_counts_split_by_group():
    origins, points = _positions(0, 2.0), _positions(1, 2.0, shape=(B, 7))
    groups = (torch.arange(7) % 2).expand(B, 7)
    view = visible_bins(origins, points, **GEOMETRY, groups=groups, num_groups=2)
    for g in (0, 1):
        bins = masked_bins(view.bins, (groups == g).unsqueeze(-2), P)
        assert torch.equal(view.counts[..., g * P:(g + 1) * P], bin_counts(bins, P))


def test_bin_rule_on_hand_built_offsets():
    r = 0.5
    offsets = torch.tensor([
        [0.0, 0.0],  # coincident: bin 0 by rule
        [0.19, 0.0],  # inside r_in
        [r, 0.0],  # angle 0 -> sector 1
        [0.0, r],  # 90 deg -> sector 3
        [-r, 0.0],  # 180 deg -> sector 5
        [0.0, -r],  # -90 deg -> sector 7
        [r * math.cos(math.radians(44)), r * math.sin(math.radians(44))],  # sector 2
        [r * math.cos(math.radians(-23)), r * math.sin(math.radians(-23))],  # sector 8
    ])
    assert radial_bins(offsets, r_in=0.2, num_sectors=8).tolist() == [0, 0, 1, 3, 5, 7, 2, 9 - 1]


def test_visibility_boundary_is_inclusive():
    positions = torch.tensor([[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0001]]])
    view = visible_bins(positions, **GEOMETRY)
    assert view.visible[0].tolist() == [[False, True, False], [True, False, False], [False, False, False]]


def test_coincident_agents_share_bin_zero_and_gradients_are_finite():
    positions = torch.zeros(B, K, 2, requires_grad=True)
    view = visible_bins(positions, **GEOMETRY)
    assert view.visible.sum().item() == B * K * (K - 1)
    assert torch.equal(view.counts[..., 0], torch.full((B, K), K - 1.0))
    norm = safe_norm(relative_positions(positions))
    norm.sum().backward()
    assert torch.isfinite(norm).all() and torch.isfinite(positions.grad).all()


def test_action_centres_hold_then_ring():
    centres = action_centres(r_in=0.2, d_lim=1.0, num_sectors=8)
    assert centres.shape == (P, 2)
    assert torch.equal(centres[0], torch.zeros(2))
    torch.testing.assert_close(centres[1:].norm(dim=-1), torch.full((8,), 0.6))
    angles = torch.atan2(centres[1:, 1], centres[1:, 0]).remainder(2 * math.pi)
    torch.testing.assert_close(angles, torch.arange(8) * (math.pi / 4), atol=1e-6, rtol=0)
    # each centre lies in its own bin
    assert radial_bins(centres, r_in=0.2, num_sectors=8).tolist() == list(range(P))


def test_nearest_action_picks_the_closest_centre():
    centres = action_centres(r_in=0.2, d_lim=1.0, num_sectors=8)
    assert torch.equal(nearest_action(centres, centres), torch.arange(P))
    assert nearest_action(torch.tensor([[0.1, 0.0], [5.0, 5.0]]), centres).tolist() == [0, 2]


def test_is_connected_on_known_graphs():
    path = torch.tensor([[0.0, 0.0], [0.9, 0.0], [1.8, 0.0], [2.7, 0.0]])
    split = torch.tensor([[0.0, 0.0], [0.9, 0.0], [3.0, 0.0], [3.9, 0.0]])
    adjacency = visible_bins(torch.stack([path, split]), **GEOMETRY).visible
    assert is_connected(adjacency).tolist() == [True, False]


def test_diameter_and_farthest_pair():
    positions = torch.tensor([[[0.0, 0.0], [3.0, 4.0], [1.0, 1.0]], [[2.0, 2.0], [2.0, 2.0], [2.0, 2.5]]])
    torch.testing.assert_close(diameter(positions), torch.tensor([5.0, 0.5]))
    pairs = farthest_pair(positions)
    assert sorted(pairs[0].tolist()) == [0, 1] and 2 in pairs[1].tolist()


@pytest.mark.parametrize("batch", [(), (2,), (3, 2)])
def test_geometry_accepts_any_leading_batch_shape(batch):
    positions = _positions(3, 2.0, shape=(*batch, K))
    view = visible_bins(positions, **GEOMETRY)
    assert view.bins.shape == (*batch, K, K) and view.counts.shape == (*batch, K, P)
    flat = visible_bins(positions.reshape(-1, K, 2), **GEOMETRY)
    assert torch.equal(view.counts.reshape(-1, K, P), flat.counts)
