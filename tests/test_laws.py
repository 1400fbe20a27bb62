"""Control laws (experts and distributed baselines) and their TorchRL policy wrappers."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import torch

from swarm_rl import keys
from swarm_rl.tasks import ParticleAssignmentEnv, RendezvousEnv
from swarm_rl.core.geometry import action_centres
from swarm_rl.evaluation import run_episodes
from swarm_rl.tasks.particle_assignment import assignment_expert
from swarm_rl.tasks.rendezvous import averaging_law, circumcenter_law, rendezvous_expert
from swarm_rl.tasks import make_policy

D_LIM = 1.0
CENTRES = action_centres(r_in=0.2, d_lim=D_LIM, num_sectors=8)  # [9, 2], ring radius 0.6


# --------------------------------------------------------------------------------------
# Independent reference computations (plain Python, float64)
# --------------------------------------------------------------------------------------
def ref_nearest_action(offset) -> int:
    """Index of the nearest action centre (lowest index on ties)."""
    best, best_d = 0, math.inf
    for idx, (cx, cy) in enumerate(CENTRES.double().tolist()):
        d = (offset[0] - cx) ** 2 + (offset[1] - cy) ** 2
        if d < best_d:
            best, best_d = idx, d
    return best


def ref_sec_centre(points) -> tuple[float, float]:
    """Centre of the smallest enclosing circle by brute force over pairs and triples."""
    pts = [tuple(map(float, p)) for p in points]
    if len(pts) == 1:
        return pts[0]

    def encloses(c, r):
        return all(math.dist(c, p) <= r * (1 + 1e-9) + 1e-12 for p in pts)

    best = None
    for a, b in itertools.combinations(pts, 2):
        c = ((a[0] + b[0]) / 2, (a[1] + b[1]) / 2)
        r = math.dist(c, a)
        if encloses(c, r) and (best is None or r < best[1]):
            best = (c, r)
    for a, b, p in itertools.combinations(pts, 3):
        bx, by, cx, cy = b[0] - a[0], b[1] - a[1], p[0] - a[0], p[1] - a[1]
        det = 2 * (bx * cy - by * cx)
        if abs(det) < 1e-12:
            continue
        bb, cc = bx * bx + by * by, cx * cx + cy * cy
        c = (a[0] + (cy * bb - by * cc) / det, a[1] + (bx * cc - cx * bb) / det)
        r = math.dist(c, a)
        if encloses(c, r) and (best is None or r < best[1]):
            best = (c, r)
    return best[0]


def adjacency_of(positions: torch.Tensor, d_lim: float = D_LIM) -> torch.Tensor:
    """[B, K, 2] -> [B, K, K] bool, distance <= d_lim, self excluded."""
    d = torch.cdist(positions.double(), positions.double())
    adj = d <= d_lim
    adj &= ~torch.eye(positions.shape[-2], dtype=torch.bool)
    return adj


# --------------------------------------------------------------------------------------
# Centralized rendezvous expert
# --------------------------------------------------------------------------------------
def test_rendezvous_expert_hand_built_state():
    # SEC of these points: the diameter circle of (0, 0) and (2, 0), centre (1, 0).
    positions = torch.tensor([[[0.0, 0.0], [2.0, 0.0], [1.0, 0.5], [1.0, 0.2], [1.0, -0.7]]])
    # Offsets (1, 0), (-1, 0), (0, -0.5), (0, -0.2), (0, 0.7): east, west, south, hold, north.
    action = rendezvous_expert(positions, CENTRES)
    assert action.shape == (1, 5) and action.dtype == torch.int64
    assert action.tolist() == [[1, 5, 7, 0, 3]]


def test_rendezvous_expert_matches_independent_computation():
    gen = torch.Generator().manual_seed(0)
    positions = torch.randn(4, 7, 2, generator=gen) * 1.5
    action = rendezvous_expert(positions, CENTRES)
    assert action.shape == (4, 7)
    for b in range(4):
        pts = positions[b].double().tolist()
        cx, cy = ref_sec_centre(pts)
        expected = [ref_nearest_action((cx - x, cy - y)) for x, y in pts]
        assert action[b].tolist() == expected


def test_rendezvous_expert_leading_batch_dims():
    gen = torch.Generator().manual_seed(1)
    positions = torch.randn(2, 3, 6, 2, generator=gen)
    action = rendezvous_expert(positions, CENTRES)
    assert action.shape == (2, 3, 6)
    assert torch.equal(action.reshape(6, 6), rendezvous_expert(positions.reshape(6, 6, 2), CENTRES))


# --------------------------------------------------------------------------------------
# Centralized assignment expert
# --------------------------------------------------------------------------------------
def test_assignment_expert_hand_built_minimax_not_min_sum():
    # 1-D: agents at x = 0, 0.6; targets at x = 0.6, 1.2. Both assignments have total 1.2,
    # the bottleneck one sends both agents east by 0.6; the other holds agent 1 and sends
    # agent 0 by 1.2.
    positions = torch.tensor([[[0.0, 0.0], [0.6, 0.0]]])
    targets = torch.tensor([[[0.6, 0.0], [1.2, 0.0]]])
    assert assignment_expert(positions, targets, CENTRES).tolist() == [[1, 1]]
    # Swapping the targets' order must not change who goes where.
    assert assignment_expert(positions, targets.flip(-2), CENTRES).tolist() == [[1, 1]]


def test_assignment_expert_matches_independent_computation():
    gen = torch.Generator().manual_seed(2)
    b, k = 5, 5
    positions = torch.randn(b, k, 2, generator=gen)
    targets = torch.randn(b, k, 2, generator=gen) + 0.5
    action = assignment_expert(positions, targets, CENTRES)
    assert action.shape == (b, k)
    for n in range(b):
        pos, tgt = positions[n].double().numpy(), targets[n].double().numpy()
        cost = np.linalg.norm(pos[:, None] - tgt[None], axis=-1)
        best = min(
            itertools.permutations(range(k)),
            key=lambda p: (max(cost[i, p[i]] for i in range(k)), sum(cost[i, p[i]] for i in range(k))),
        )
        expected = [ref_nearest_action(tgt[best[i]] - pos[i]) for i in range(k)]
        assert action[n].tolist() == expected


# --------------------------------------------------------------------------------------
# Distributed laws
# --------------------------------------------------------------------------------------
def test_distributed_laws_hand_built_agent_zero():
    # Agent 0 sees 1..4 (all within d_lim); agent 5 is far away and unseen.
    positions = torch.tensor(
        [[[0.0, 0.0], [0.9, 0.0], [0.0, 0.9], [0.8, 0.0], [0.7, 0.0], [5.0, 5.0]]]
    )
    adjacency = adjacency_of(positions)
    assert adjacency[0, 0].tolist() == [False, True, True, True, True, False]
    # SEC of agent 0 and its neighbours: centre (0.45, 0.45) -> north-east sector (action 2).
    assert circumcenter_law(positions, adjacency, CENTRES)[0, 0].item() == 2
    # Mean of agent 0 and its neighbours: (0.48, 0.18) -> east sector (action 1).
    assert averaging_law(positions, adjacency, CENTRES)[0, 0].item() == 1
    # Agent 5 sees nobody: both laws hold.
    assert circumcenter_law(positions, adjacency, CENTRES)[0, 5].item() == 0
    assert averaging_law(positions, adjacency, CENTRES)[0, 5].item() == 0


@pytest.mark.parametrize("law", [circumcenter_law, averaging_law])
def test_distributed_laws_match_independent_computation(law):
    gen = torch.Generator().manual_seed(3)
    positions = torch.rand(3, 6, 2, generator=gen) * 2.0
    adjacency = adjacency_of(positions)
    action = law(positions, adjacency, CENTRES)
    assert action.shape == (3, 6) and action.dtype == torch.int64
    for b, i in itertools.product(range(3), range(6)):
        seen = [i] + [j for j in range(6) if adjacency[b, i, j]]
        rel = [(positions[b, j] - positions[b, i]).double().tolist() for j in seen]
        if law is circumcenter_law:
            goal = ref_sec_centre(rel)
        else:
            goal = (sum(r[0] for r in rel) / len(rel), sum(r[1] for r in rel) / len(rel))
        assert action[b, i].item() == ref_nearest_action(goal)


@pytest.mark.parametrize("law", [circumcenter_law, averaging_law])
def test_distributed_laws_are_local(law):
    """Moving an agent j that i does not see (and keeping it unseen) leaves i's action."""
    gen = torch.Generator().manual_seed(4)
    b, k = 6, 7
    positions = torch.rand(b, k, 2, generator=gen) * 2.5
    adjacency = adjacency_of(positions)
    before = law(positions, adjacency, CENTRES)
    checked = 0
    for n, i, j in itertools.product(range(b), range(k), range(k)):
        if i == j or adjacency[n, i, j]:
            continue
        for _ in range(5):  # a few random new places for j, all still unseen by i
            moved = positions.clone()
            moved[n, j] = torch.rand(2, generator=gen) * 6 - 2
            if (moved[n, j] - positions[n, i]).norm() <= D_LIM * 1.01:
                continue
            after = law(moved, adjacency_of(moved), CENTRES)
            assert after[n, i] == before[n, i], (n, i, j)
            checked += 1
    assert checked > 50  # the test actually moved non-neighbours


@pytest.mark.parametrize("law", [circumcenter_law, averaging_law])
def test_distributed_laws_depend_on_neighbours(law):
    """Sanity check of the locality test: moving a neighbour does change the action."""
    positions = torch.tensor([[[0.0, 0.0], [0.9, 0.0], [3.0, 3.0]]])
    moved = torch.tensor([[[0.0, 0.0], [0.0, 0.9], [3.0, 3.0]]])
    a = law(positions, adjacency_of(positions), CENTRES)[0, 0].item()
    c = law(moved, adjacency_of(moved), CENTRES)[0, 0].item()
    assert (a, c) == (1, 3)  # east, then north


def test_distributed_laws_ignore_positions_outside_adjacency():
    """The laws read positions only through the given adjacency, even an asymmetric one."""
    positions = torch.tensor([[[0.0, 0.0], [0.9, 0.0], [0.0, 0.8]]])
    adjacency = torch.zeros(1, 3, 3, dtype=torch.bool)
    adjacency[0, 0, 2] = True  # 0 sees only 2; nobody else sees anybody
    for law in (circumcenter_law, averaging_law):
        action = law(positions, adjacency, CENTRES)
        assert action.tolist() == [[3, 0, 0]]  # 0 heads north (offset (0, 0.4)); 1, 2 hold


@pytest.mark.parametrize("law", [circumcenter_law, averaging_law])
def test_no_neighbours_hold(law):
    positions = torch.tensor([[[0.0, 0.0], [3.0, 0.0], [0.0, 3.0], [-3.0, -3.0]]])
    adjacency = adjacency_of(positions)
    assert not adjacency.any()
    assert law(positions, adjacency, CENTRES).tolist() == [[0, 0, 0, 0]]


def test_circumcenter_no_neighbours_hold_in_mixed_batch():
    gen = torch.Generator().manual_seed(5)
    positions = torch.rand(4, 5, 2, generator=gen) * 3
    positions[:, 0] = torch.tensor([20.0, 20.0])  # agent 0 is isolated in every swarm
    adjacency = adjacency_of(positions)
    assert not adjacency[:, 0].any()
    assert (circumcenter_law(positions, adjacency, CENTRES)[:, 0] == 0).all()


# --------------------------------------------------------------------------------------
# Policies
# --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def rendezvous_env():
    return RendezvousEnv(num_agents=5, batch_size=[3], seed=0)


@pytest.fixture(scope="module")
def assignment_env():
    return ParticleAssignmentEnv(num_agents=4, batch_size=[2], seed=0)


@pytest.mark.parametrize("name", ["centralized", "circumcenter", "averaging"])
def test_make_policy_rendezvous_writes_valid_action(rendezvous_env, name):
    env = rendezvous_env
    policy = make_policy(name, env)
    td = env.reset()
    out = policy(td)
    action = out.get(keys.ACTION)
    assert action.shape == (3, 5) and action.dtype == torch.int64
    assert env.full_action_spec[keys.ACTION].is_in(action)
    # The action is the law applied to the state the policy reads.
    positions, adjacency = td.get(keys.POSITIONS), td.get(keys.ADJACENCY)
    law = {"centralized": None, "circumcenter": circumcenter_law, "averaging": averaging_law}[name]
    expected = (
        rendezvous_expert(positions, env.action_centres)
        if law is None
        else law(positions, adjacency, env.action_centres)
    )
    assert torch.equal(action, expected)
    env.step(out)  # the env accepts it


def test_make_policy_centralized_equals_env_expert_label(rendezvous_env):
    td = rendezvous_env.reset()
    action = make_policy("centralized", rendezvous_env)(td).get(keys.ACTION)
    assert torch.equal(action, td.get(keys.EXPERT_ACTION))


def test_make_policy_particle_assignment_centralized(assignment_env):
    env = assignment_env
    td = env.reset()
    action = make_policy("centralized", env)(td).get(keys.ACTION)
    assert action.shape == (2, 4)
    assert env.full_action_spec[keys.ACTION].is_in(action)
    assert torch.equal(action, td.get(keys.EXPERT_ACTION))
    expected = assignment_expert(td.get(keys.POSITIONS), td.get(keys.TARGETS), env.action_centres)
    assert torch.equal(action, expected)


def test_make_policy_unknown_name_raises(rendezvous_env):
    with pytest.raises(ValueError, match="no_such_policy"):
        make_policy("no_such_policy", rendezvous_env)


def test_make_policy_circumcenter_for_particle_assignment_raises(assignment_env):
    with pytest.raises(ValueError, match="circumcenter"):
        make_policy("circumcenter", assignment_env)


def test_centralized_policy_reaches_rendezvous():
    env = RendezvousEnv(num_agents=5, batch_size=[6], seed=0)
    episodes = run_episodes(env, make_policy("centralized", env))
    assert episodes.times.shape == (6,)
    assert torch.isfinite(episodes.times).all(), episodes.times
    assert (episodes.times >= 1).all() and (episodes.times <= env.horizon).all()
    assert torch.equal(episodes.times, episodes.times.round())  # whole steps
    assert episodes.success.all()
