import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_rl.core.geometry import visible_bins
from swarm_rl.modules.routing import route


def _oracle(message_out, bins, *, reduce, self_messages):
    """Loop over every (i, j) edge: j sends out[j, bin of i seen from j] to i's bin of j."""
    b_size, k, p, n = message_out.shape
    total = torch.zeros(b_size, k, p, n, dtype=torch.float64)
    count = torch.zeros(b_size, k, p, dtype=torch.float64)
    for b in range(b_size):
        for i in range(k):
            if self_messages:
                total[b, i, 0] += message_out[b, i, 0].double()
                count[b, i, 0] += 1
            for j in range(k):
                if bins[b, i, j] < p and bins[b, j, i] < p:
                    total[b, i, bins[b, i, j]] += message_out[b, j, bins[b, j, i]].double()
                    count[b, i, bins[b, i, j]] += 1
    inflow = total / count.clamp_min(1).unsqueeze(-1)
    return (inflow.sum(-2) if reduce == "sum" else inflow).float()


@settings(max_examples=25, deadline=None)
@given(
    b=st.integers(1, 3), k=st.integers(1, 7), sectors=st.integers(1, 8), n=st.integers(1, 5),
    scale=st.floats(0.2, 3.0), seed=st.integers(0, 10_000),
    reduce=st.sampled_from(["mean", "sum"]), self_messages=st.booleans(),
)
def test_route_matches_a_loop_over_edges(b, k, sectors, n, scale, seed, reduce, self_messages):
    gen = torch.Generator().manual_seed(seed)
    positions = scale * torch.rand(b, k, 2, generator=gen)
    bins = visible_bins(positions, d_lim=1.0, r_in=0.2, num_sectors=sectors).bins
    message_out = torch.randn(b, k, sectors + 1, n, generator=gen)
    got = route(message_out, bins, reduce=reduce, self_messages=self_messages)
    torch.testing.assert_close(got, _oracle(message_out, bins, reduce=reduce, self_messages=self_messages))


def test_each_neighbour_receives_the_outflow_for_its_own_bin():
    # agent 1 at angle 0 from agent 0 (bin 1 of 0); agent 0 at 180 deg from agent 1 (bin 5 of 1)
    positions = torch.tensor([[[0.0, 0.0], [0.5, 0.0]]])
    bins = visible_bins(positions, d_lim=1.0, r_in=0.2, num_sectors=8).bins
    out = torch.arange(2 * 9 * 1, dtype=torch.float32).reshape(1, 2, 9, 1)
    inflow = route(out, bins)
    assert inflow[0, 0, 1, 0] == out[0, 1, 5, 0]  # 0 hears what 1 sent towards bin 5
    assert inflow[0, 1, 5, 0] == out[0, 0, 1, 0]
    others = [p for p in range(9) if p != 1]
    assert inflow[0, 0, others].eq(0).all()  # empty bins get zeros


def test_zero_message_size_is_the_silent_channel():
    bins = visible_bins(torch.rand(3, 5, 2), d_lim=1.0, r_in=0.2, num_sectors=8).bins
    assert route(torch.zeros(3, 5, 9, 0), bins).shape == (3, 5, 9, 0)
    assert route(torch.zeros(3, 5, 9, 0), bins, reduce="sum").shape == (3, 5, 0)


def test_route_is_differentiable_in_the_outflow():
    positions = torch.tensor([[[0.0, 0.0], [0.5, 0.0], [3.0, 3.0]]])
    bins = visible_bins(positions, d_lim=1.0, r_in=0.2, num_sectors=8).bins
    out = torch.zeros(1, 3, 9, 4, requires_grad=True)
    route(out, bins, reduce="sum")[0, 0].sum().backward()
    assert out.grad[0, 1, 5].eq(1).all()  # the slot agent 1 used for agent 0
    assert out.grad.abs().sum() == 4  # and nothing else, in particular not the isolated agent


def test_route_rejects_mismatched_shapes():
    with pytest.raises(ValueError, match="neighbour_bins"):
        route(torch.zeros(3, 5, 9, 2), torch.zeros(3, 4, 4, dtype=torch.long))
    with pytest.raises(ValueError, match="reduce"):
        route(torch.zeros(1, 2, 9, 2), torch.zeros(1, 2, 2, dtype=torch.long), reduce="max")
