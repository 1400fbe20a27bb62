"""The sparse layout (cell lists, neighbour lists) gives what the dense K x K path gives."""

import pytest
import torch
from torchrl.envs.utils import check_env_specs

from swarm_rl import keys
from swarm_rl.tasks import make_env, task_names
from swarm_rl.envs._base import AUTO_SPARSE_FROM
from swarm_rl.core.dynamics import repulsion
from swarm_rl.core.geometry import action_centres, is_connected, pairwise_squared_distances, visibility, visible_bins
from swarm_rl.core.neighbours import (
    diameter_sparse,
    is_connected_lists,
    is_connected_pairs,
    list_adjacency,
    neighbour_view,
)
from swarm_rl.core.cells import radius_pairs
from swarm_rl.tasks.rendezvous import averaging_law, circumcenter_law
from swarm_rl.modules.channel import MessageChannel
from swarm_rl.modules.policy import DistributedPolicyNet
from swarm_rl.modules.routing import route
from swarm_rl.transforms import NeighbourGraph

S, P = 8, 9


@pytest.fixture(autouse=True, params=["cells", "all_pairs"])
def pair_search(request, monkeypatch):
    """Every test runs with the cell list and with the all-pairs search of small sets."""
    from swarm_rl.core import cells

    monkeypatch.setattr(cells, "ALL_PAIRS_BELOW", 0 if request.param == "cells" else 1 << 40)
    return request.param
GEOMETRY = {"d_lim": 1.0, "r_in": 0.2, "num_sectors": S}
CENTRES = action_centres(r_in=0.2, d_lim=1.0, num_sectors=S)


def _swarm(seed: int, b: int, k: int, scale: float, *, lattice: float = 0.0) -> torch.Tensor:
    """Random points; coincident agents (0 and 1); ``lattice > 0`` snaps every point to a
    grid of that spacing (many pairs exactly at d_lim, points exactly on cell boundaries)."""
    gen = torch.Generator().manual_seed(seed)
    x = scale * torch.rand(b, k, 2, generator=gen) - scale / 3
    if k > 1:
        x[:, 1] = x[:, 0]
    if lattice:
        x = (x / lattice).round() * lattice
    return x


SWARMS = [  # (seed, B, K, scale, lattice)
    (0, 3, 5, 1.0, 0.0),
    (1, 4, 40, 4.0, 0.0),
    (2, 2, 120, 6.0, 0.0),
    (3, 3, 60, 3.0, 0.5),  # integer multiples of d_lim / 2: exact ties at d_lim and on cell edges
    (4, 2, 30, 2.0, 0.25),
    (5, 2, 7, 0.0, 0.0),  # every agent at the origin: a complete graph, all in bin 0
    (6, 3, 6, 80.0, 0.0),  # spread out: mostly empty neighbourhoods
    (7, 2, 1, 1.0, 0.0),  # K = 1
]


def _dense_from_lists(neighbours: torch.Tensor, bins: torch.Tensor, k: int) -> torch.Tensor:
    """[*B, K, K] neighbour_bins of the dense layout rebuilt from lists."""
    dense = torch.full((*neighbours.shape[:-1], k + 1), P, dtype=torch.int64)
    return dense.scatter_(-1, neighbours, bins)[..., :k]


@pytest.mark.parametrize("seed,b,k,scale,lattice", SWARMS)
def test_neighbour_lists_hold_the_dense_graph_bins_and_counts(seed, b, k, scale, lattice):
    x = _swarm(seed, b, k, scale, lattice=lattice)
    dense = visible_bins(x, **GEOMETRY)
    view = neighbour_view(x, **GEOMETRY)
    assert torch.equal(list_adjacency(view.neighbours), dense.visible)
    assert torch.equal(_dense_from_lists(view.neighbours, view.bins, k), dense.bins)
    assert torch.equal(view.counts, dense.counts)
    assert view.neighbours.shape[-1] == max(int(dense.visible.sum(-1).max()), 1)  # D = largest degree
    listed = view.neighbours < k
    assert torch.equal(view.bins == P, ~listed)  # padding carries bin P
    assert (view.neighbours.diff(dim=-1) > 0)[listed[..., 1:]].all()  # ascending


def test_cell_list_finds_pairs_exactly_at_d_lim_for_an_inexact_radius():
    d_lim = 0.3  # not a binary fraction: the lattice's pairs sit on the limit up to rounding
    x = _swarm(8, 3, 80, 3.0, lattice=0.3)
    sq = pairwise_squared_distances(x)
    dense = visibility(sq, d_lim, exclude_self=True)
    assert torch.equal(list_adjacency(neighbour_view(x, d_lim=d_lim, r_in=0.1, num_sectors=S).neighbours), dense)


@pytest.mark.parametrize("seed,b,k,scale,lattice", SWARMS[:5])
def test_points_of_another_set_match_the_dense_view_with_groups(seed, b, k, scale, lattice):
    x = _swarm(seed, b, k, scale, lattice=lattice)
    targets = _swarm(seed + 100, b, k + 3, scale, lattice=lattice)
    groups = (torch.arange(k + 3) % 2).expand(b, k + 3)
    dense = visible_bins(x, targets, **GEOMETRY, groups=groups, num_groups=2)
    view = neighbour_view(x, targets, **GEOMETRY, groups=groups, num_groups=2)
    assert torch.equal(view.counts, dense.counts)
    rebuilt = torch.zeros(b, k, k + 4, dtype=torch.bool).scatter_(-1, view.neighbours, True)[..., : k + 3]
    assert torch.equal(rebuilt, dense.visible)


def test_candidate_chunks_and_searches_do_not_change_the_pairs():
    x = _swarm(9, 2, 150, 3.0)
    whole = radius_pairs(x, radius=1.0, all_pairs_below=0)
    for other in (radius_pairs(x, radius=1.0, chunk=64, all_pairs_below=0), radius_pairs(x, radius=1.0)):
        for a, b in zip(whole, other):
            assert torch.equal(a, b)


@pytest.mark.parametrize("seed,b,k,scale,lattice", SWARMS)
def test_connectivity_of_the_lists_matches_the_dense_test(seed, b, k, scale, lattice):
    x = _swarm(seed, b, k, scale, lattice=lattice)
    dense = is_connected(visible_bins(x, **GEOMETRY).visible)
    view = neighbour_view(x, **GEOMETRY)
    assert torch.equal(is_connected_lists(view.neighbours), dense)
    assert torch.equal(is_connected_pairs(view.pairs, batch=(b,), num_agents=k), dense)


def test_connectivity_sees_both_outcomes():
    x = torch.tensor([[[0.0, 0.0], [0.9, 0.0], [1.8, 0.0]], [[0.0, 0.0], [0.9, 0.0], [2.0, 0.0]]])
    assert is_connected_lists(neighbour_view(x, **GEOMETRY).neighbours).tolist() == [True, False]


@pytest.mark.parametrize("seed,b,k,scale,lattice", SWARMS)
def test_diameter_without_the_matrix_equals_the_dense_one(seed, b, k, scale, lattice):
    x = _swarm(seed, b, k, scale, lattice=lattice)
    dense = pairwise_squared_distances(x).flatten(-2).amax(-1).sqrt()
    assert torch.equal(diameter_sparse(x), dense)
    if k > 2:
        working = torch.rand(b, k, generator=torch.Generator().manual_seed(seed)) < 0.6
        working[:, 2] = True
        sq = torch.where(working.unsqueeze(-1) & working.unsqueeze(-2), pairwise_squared_distances(x), 0.0)
        assert torch.equal(diameter_sparse(x, working), sq.flatten(-2).amax(-1).sqrt())


@pytest.mark.parametrize("shape", ["line", "ring"])
def test_diameter_of_elongated_and_hollow_swarms(shape):
    gen = torch.Generator().manual_seed(1)
    t = torch.rand(3, 400, generator=gen) * 6.283
    if shape == "line":
        x = torch.stack([10 * t, 0.3 * torch.rand(3, 400, generator=gen)], -1)
    else:
        x = torch.stack([5 * t.cos(), 5 * t.sin()], -1)
    assert torch.equal(diameter_sparse(x), pairwise_squared_distances(x).flatten(-2).amax(-1).sqrt())


def _asymmetric_bins(k: int, seed: int) -> torch.Tensor:
    """A random directed graph with random bins, dense layout [2, K, K]."""
    gen = torch.Generator().manual_seed(seed)
    sees = torch.rand(2, k, k, generator=gen) < 0.3
    sees &= ~torch.eye(k, dtype=torch.bool)
    return torch.where(sees, torch.randint(P, (2, k, k), generator=gen), P)


def _lists_of(dense_bins: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Neighbour lists (ascending, padding K) and their bins from a dense bins tensor."""
    k = dense_bins.shape[-1]
    listed = dense_bins < P
    width = max(int(listed.sum(-1).max()), 1)
    order = torch.where(listed, torch.arange(k), k).sort(-1).values[..., :width]
    bins = torch.cat([dense_bins, torch.full((*dense_bins.shape[:-1], 1), P)], -1).gather(-1, order)
    return order, bins


@pytest.mark.parametrize("reduce", ["mean", "sum"])
@pytest.mark.parametrize("self_messages", [False, True])
@pytest.mark.parametrize("seed,b,k,scale,lattice", SWARMS)
def test_routed_inflow_is_the_same_in_both_layouts(reduce, self_messages, seed, b, k, scale, lattice):
    x = _swarm(seed, b, k, scale, lattice=lattice)
    dense, view = visible_bins(x, **GEOMETRY), neighbour_view(x, **GEOMETRY)
    out = torch.randn(b, k, P, 4, generator=torch.Generator().manual_seed(seed))
    expected = route(out, dense.bins, reduce=reduce, self_messages=self_messages)
    got = route(out, view.bins, neighbours=view.neighbours, reduce=reduce, self_messages=self_messages)
    assert torch.equal(got, expected)


def test_routing_of_lists_of_an_asymmetric_graph():
    bins = _asymmetric_bins(7, 0)
    neighbours, list_bins = _lists_of(bins)
    out = torch.randn(2, 7, P, 3)
    assert torch.equal(route(out, list_bins, neighbours=neighbours), route(out, bins))
    assert route(out, list_bins, neighbours=neighbours).abs().sum() > 0


def test_routing_lists_of_the_wrong_shape_name_them():
    with pytest.raises(ValueError, match="neighbours and neighbour_bins"):
        route(torch.zeros(2, 5, P, 3), torch.full((2, 5, 3), P), neighbours=torch.full((2, 5, 2), 5))


def test_silent_senders_and_full_dropout_in_both_layouts():
    x = _swarm(1, 4, 40, 4.0)
    dense, view = visible_bins(x, **GEOMETRY), neighbour_view(x, **GEOMETRY)
    out = torch.randn(4, 40, P, 3)
    silent = torch.rand(4, 40, generator=torch.Generator().manual_seed(2)) < 0.3
    channel = MessageChannel()
    a = channel(out, dense.bins, reduce="mean", self_messages=False, silent=silent)
    b = channel(out, view.bins, reduce="mean", self_messages=False, silent=silent, neighbours=view.neighbours)
    assert torch.equal(a, b)
    assert not torch.equal(a, route(out, dense.bins))  # the silence mattered
    lost = MessageChannel(dropout=1.0)
    assert lost(out, view.bins, reduce="sum", self_messages=False, neighbours=view.neighbours).abs().sum() == 0


@pytest.mark.parametrize("aggregate", ["sum", "concat"])
def test_policy_logits_over_several_steps_are_the_same_in_both_layouts(aggregate):
    torch.manual_seed(0)
    net = DistributedPolicyNet(obs_dim=P, num_bins=P, comm_size=4, aggregate=aggregate, hidden=(16,))
    x = _swarm(2, 3, 50, 4.0)
    dense, view = visible_bins(x, **GEOMETRY), neighbour_view(x, **GEOMETRY)
    inflow_d = inflow_s = torch.zeros(3, 50, *net.inflow_shape)
    for _ in range(3):
        logits_d, inflow_d = net.step(dense.counts, inflow_d, dense.bins)
        logits_s, inflow_s = net.step(view.counts, inflow_s, view.bins, neighbours=view.neighbours)
        assert torch.equal(logits_d, logits_s)
    assert torch.equal(inflow_d, inflow_s)


@pytest.mark.parametrize("law", [circumcenter_law, averaging_law])
@pytest.mark.parametrize("seed,b,k,scale,lattice", SWARMS)
def test_distributed_laws_act_alike_on_neighbour_lists(law, seed, b, k, scale, lattice):
    x = _swarm(seed, b, k, scale, lattice=lattice)
    dense, view = visible_bins(x, **GEOMETRY), neighbour_view(x, **GEOMETRY)
    assert torch.equal(law(x, view.neighbours, CENTRES), law(x, dense.visible, CENTRES))


def test_sparse_repulsion_equals_the_dense_one():
    x = _swarm(3, 3, 60, 1.5, lattice=0.05)
    assert torch.equal(repulsion(x, safety_radius=0.15, gain=3.0, sparse=True),
                       repulsion(x, safety_radius=0.15, gain=3.0))


# ----- environments -------------------------------------------------------------------
TASKS = task_names()  # every registered task


@pytest.mark.parametrize("task", TASKS)
def test_sparse_env_specs_check(task):
    env = make_env(task, num_agents=6, batch_size=[3], seed=0, neighbours="sparse")
    check_env_specs(env)
    td = env.reset()
    assert keys.ADJACENCY not in td.keys(True)
    assert td[keys.NEIGHBOURS].shape[:2] == (3, 6) and td[keys.NEIGHBOURS].shape == td[keys.NEIGHBOUR_BINS].shape


def _expert_rollout(task: str, layout: str, steps: int, **kwargs) -> list:
    """A seeded rollout driven by the expert's labels, with the collector's partial resets."""
    env = make_env(task, num_agents=30, batch_size=[3], seed=3, neighbours=layout, **kwargs)
    td, out = env.reset(), []
    for _ in range(steps):
        td.set(keys.ACTION, td[keys.EXPERT_ACTION])
        step, td = env.step_and_maybe_reset(td)
        out.append(step)
    return out


@pytest.mark.parametrize("task,kwargs", [("rendezvous", {"eps": 3.0}), ("particle_assignment", {"eps": 0.6})])
def test_a_seeded_rollout_is_the_same_in_both_layouts(task, kwargs):
    dense, sparse = _expert_rollout(task, "dense", 25, **kwargs), _expert_rollout(task, "sparse", 25, **kwargs)
    resets = 0
    for d, s in zip(dense, sparse):
        for key in (keys.OBSERVATION, keys.EXPERT_ACTION, keys.POSITIONS, ("next", *keys.OBSERVATION),
                    ("next", *keys.EXPERT_ACTION), ("next", *keys.REWARD), ("next", "done")):
            assert torch.equal(d[key], s[key]), key
        k = d[keys.POSITIONS].shape[-2]
        assert torch.equal(_dense_from_lists(s[keys.NEIGHBOURS], s[keys.NEIGHBOUR_BINS], k), d[keys.NEIGHBOUR_BINS])
        resets += int(d["next", "done"].sum())
    assert resets > 0  # partial resets were exercised


def test_auto_layout_is_dense_below_the_threshold_and_sparse_from_it():
    assert not make_env("rendezvous", num_agents=AUTO_SPARSE_FROM - 1, seed=0).sparse
    assert make_env("rendezvous", num_agents=AUTO_SPARSE_FROM, seed=0, expert_labels=False).sparse
    assert not make_env("rendezvous", num_agents=AUTO_SPARSE_FROM, seed=0, neighbours="dense").sparse


def test_unknown_layout_names_the_option():
    with pytest.raises(ValueError, match="neighbours must be one of dense, sparse, auto"):
        make_env("rendezvous", num_agents=5, neighbours="lists")


def test_neighbour_graph_transform_reproduces_the_sparse_env():
    env = make_env("rendezvous", num_agents=25, batch_size=[3], seed=1, neighbours="sparse")
    td = env.reset()
    out = NeighbourGraph(neighbours="sparse").graph(td[keys.POSITIONS])
    assert torch.equal(out[keys.NEIGHBOURS], td[keys.NEIGHBOURS])
    assert torch.equal(out[keys.NEIGHBOUR_BINS], td[keys.NEIGHBOUR_BINS])
    assert torch.equal(out[keys.OBSERVATION], td[keys.OBSERVATION])
    with pytest.raises(ValueError, match="needs neighbours='dense'"):
        NeighbourGraph(neighbours="sparse", noise=0.1)


def test_shipped_policy_evaluates_alike_in_both_layouts():
    from swarm_rl.evaluation import evaluate

    rows = {layout: evaluate(policies=["checkpoints/rendezvous_n25.pt", "circumcenter"], agents=[12], trials=4,
                             seed=5, env_kwargs={"neighbours": layout, "horizon": 60}, progress=False)
            for layout in ("dense", "sparse", "auto")}
    assert rows["dense"] == rows["sparse"] == rows["auto"]
    assert any(row["successes"] for row in rows["dense"])


def test_a_collector_of_the_learned_policy_runs_alike_on_both_layouts():
    from torchrl.collectors import Collector
    from torchrl.envs import Compose, InitTracker, TransformedEnv

    from swarm_rl.modules.policy import make_actor, make_primer

    batches = {}
    for layout in ("dense", "sparse"):
        env = make_env("rendezvous", num_agents=20, batch_size=[4], seed=2, neighbours=layout, eps=2.5,
                       expert_labels=False)
        torch.manual_seed(1)
        net = DistributedPolicyNet(obs_dim=P, num_bins=P, comm_size=4, hidden=(16,))
        env = TransformedEnv(env, Compose(InitTracker(), make_primer(net, 20)))
        collector = Collector(env, make_actor(net), frames_per_batch=120, total_frames=120,
                              auto_register_policy_transforms=False)
        batches[layout] = next(iter(collector))
        collector.shutdown()
    dense, sparse = batches["dense"], batches["sparse"]
    assert dense["next", "done"].sum() > 0  # the batch crossed partial resets
    for key in (keys.ACTION, ("next", *keys.OBSERVATION), ("next", *keys.MESSAGE), keys.LOGITS):
        assert torch.equal(dense[key], sparse[key]), key


def test_training_envs_keep_the_dense_layout():
    from swarm_rl.trainers.config import load_config, training_params

    assert training_params(load_config(["env.params.horizon=300"])) == {"horizon": 300, "neighbours": "dense"}
    with pytest.raises(ValueError, match="env.params.neighbours: training needs the dense layout"):
        training_params(load_config(["env.params.neighbours=sparse"]))


def test_unrolled_segments_give_the_same_logits_in_both_layouts():
    from tensordict import TensorDict

    from swarm_rl.core.neighbours import widen_lists
    from swarm_rl.modules.unroll import unroll

    torch.manual_seed(0)
    net = DistributedPolicyNet(obs_dim=P, num_bins=P, comm_size=3, hidden=(8,))
    steps = [_swarm(seed, 2, 30, 3.0) for seed in range(4)]  # [N = 2, K = 30] at l = 4 steps
    dense = [visible_bins(x, **GEOMETRY) for x in steps]
    views = [neighbour_view(x, **GEOMETRY) for x in steps]
    width = max(v.neighbours.shape[-1] for v in views)  # a stored segment has one list width
    lists = [widen_lists(v.neighbours, v.bins, width=width, num_agents=30, num_bins=P) for v in views]
    common = {keys.OBSERVATION: torch.stack([d.counts for d in dense], 1),
              keys.MESSAGE: torch.randn(2, 4, 30, 3), keys.IS_INIT: torch.zeros(2, 4, 1, dtype=torch.bool)}
    segment_d = TensorDict({**common, keys.NEIGHBOUR_BINS: torch.stack([d.bins for d in dense], 1)}, batch_size=[2, 4])
    segment_s = TensorDict({**common, keys.NEIGHBOUR_BINS: torch.stack([b for _, b in lists], 1),
                            keys.NEIGHBOURS: torch.stack([n for n, _ in lists], 1)}, batch_size=[2, 4])
    assert torch.equal(unroll(net, segment_d), unroll(net, segment_s))
