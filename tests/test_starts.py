import math

import pytest
import torch

from swarm_rl import keys
from swarm_rl.cli import env_options, main
from swarm_rl.tasks import RendezvousEnv
from swarm_rl.core.geometry import diameter, is_connected, pairwise_squared_distances, visibility
from swarm_rl.envs.starts import (
    START_FAMILIES, START_OPTIONS, START_SAMPLERS, blob_sigma, join_stragglers, sample_disc, sample_mixed,
    sample_start, start_families,
)

UNIFORM = [name for name in START_FAMILIES if name != "blob"]


def _mean_nearest_neighbour(points: torch.Tensor) -> float:
    d = torch.cdist(points, points)  # [n, K, K]
    d.diagonal(dim1=-2, dim2=-1).fill_(math.inf)
    return d.amin(-1).mean().item()


def _min_width(points: torch.Tensor, angles: int = 720) -> torch.Tensor:
    """Narrowest extent of each point set over directions: [n, K, 2] -> [n]."""
    theta = torch.arange(angles) * (math.pi / angles)
    proj = points @ torch.stack([theta.cos(), theta.sin()])  # [n, K, A]
    return (proj.amax(-2) - proj.amin(-2)).amin(-1)


@pytest.mark.parametrize("name", UNIFORM)
def test_uniform_families_have_the_disc_area_per_agent(name):
    # uniform points at density rho have mean nearest-neighbour distance 0.5 / sqrt(rho)
    # (edge effects aside, small at this K); an area 10% off moves it by 5%
    k = 2000
    radius = math.sqrt(k / 10)
    points = START_SAMPLERS[name]((3, k), radius, torch.Generator().manual_seed(1), "cpu")
    assert points.shape == (3, k, 2)
    expected = 0.5 * math.sqrt(math.pi * radius**2 / k)
    assert _mean_nearest_neighbour(points) == pytest.approx(expected, rel=0.04)


def test_blob_has_the_disc_second_moment_and_a_denser_centre():
    k, radius = 3000, 7.0
    gen = torch.Generator().manual_seed(2)
    blob = sample_start("blob", (4, k), radius, gen, "cpu")
    disc = sample_disc((4, k), radius, gen, "cpu")
    assert blob.square().sum(-1).mean().item() == pytest.approx(radius**2 / 2, rel=0.03)
    inner = lambda x: (x.norm(dim=-1) < radius / 2).float().mean().item()  # noqa: E731
    assert inner(disc) == pytest.approx(0.25, abs=0.02)
    assert inner(blob) > 0.3
    assert blob.norm(dim=-1).max() <= 1.5 * blob_sigma(radius) + 1e-5


def test_ring_leaves_its_inner_half_empty():
    radius = 4.0
    ring = sample_start("ring", (5, 300), radius, torch.Generator().manual_seed(3), "cpu")
    outer = 2 * radius / math.sqrt(3)
    r = ring.norm(dim=-1)
    assert r.min() >= outer / 2 - 1e-5 and r.max() <= outer + 1e-5


@pytest.mark.parametrize("start", START_OPTIONS)
def test_starts_of_every_family_are_connected_and_not_done_after_reset(start):
    env = RendezvousEnv(num_agents=30, batch_size=[6], seed=4, start=start)
    td = env.reset()
    assert td[keys.POSITIONS].shape == (6, 30, 2)
    assert is_connected(td[keys.ADJACENCY]).all()
    assert (td[keys.DIAMETER] > env.eps).all() and not td["done"].any()


def test_disc_start_draws_the_numbers_of_the_disc_sampler():
    # the disc start is the sampler of before the families: the env's rejection loop
    # (one throw-away batch, then rounds of candidates) over sample_disc, redone here
    k, b, seed = 7, 5, 11
    starts = [RendezvousEnv(num_agents=k, batch_size=[b], seed=seed, **kw).reset()[keys.POSITIONS]
              for kw in ({}, {"start": "disc"})]
    gen = torch.Generator().manual_seed(seed)
    radius = RendezvousEnv(num_agents=k, seed=0).swarm_radius
    accepted = sample_disc((b, k), radius, gen, "cpu")
    pending = torch.ones(b, dtype=torch.bool)
    while pending.any():
        idx = pending.nonzero().squeeze(-1)
        candidates = sample_disc((len(idx), k), radius, gen, "cpu")
        ok = is_connected(visibility(pairwise_squared_distances(candidates), 1.0, exclude_self=True))
        ok &= diameter(candidates) > 0.7
        accepted[idx[ok]] = candidates[ok]
        pending[idx[ok]] = False
    assert torch.equal(starts[0], accepted) and torch.equal(starts[1], accepted)


def test_mixed_start_draws_a_family_per_swarm():
    n, k, radius = 40, 9, 2.0
    mixed = sample_mixed((n, k), radius, torch.Generator().manual_seed(5), "cpu")
    gen = torch.Generator().manual_seed(5)
    family = torch.randint(len(START_FAMILIES), (n,), generator=gen)
    assert len(family.unique()) == len(START_FAMILIES)  # every family drawn at this n and seed
    for index, name in enumerate(START_FAMILIES):
        rows = (family == index).nonzero().squeeze(-1)
        assert torch.equal(mixed[rows], START_SAMPLERS[name]((len(rows), k), radius, gen, "cpu")), name


def test_joined_start_draws_among_the_listed_families_with_their_weights():
    assert start_families("mixed+line") == (*START_FAMILIES, "line")
    assert start_families("disc+line+line") == ("disc", "line", "line")
    assert start_families("ring") == ("ring",)
    n, k, radius = 30, 7, 2.0
    joined = sample_start("disc+line+line", (n, k), radius, torch.Generator().manual_seed(3), "cpu")
    gen = torch.Generator().manual_seed(3)
    family = torch.randint(3, (n,), generator=gen)  # one of the three listed names per swarm
    disc, line = (family == 0).nonzero().squeeze(-1), (family > 0).nonzero().squeeze(-1)
    assert len(disc) and len(line) > len(disc)  # the line, listed twice, drawn more often here
    assert torch.equal(joined[disc], START_SAMPLERS["disc"]((len(disc), k), radius, gen, "cpu"))
    assert torch.equal(joined[line], START_SAMPLERS["line"]((len(line), k), radius, gen, "cpu"))
    # "mixed" alone draws exactly as before the "+" form existed
    assert torch.equal(sample_start("mixed", (n, k), radius, torch.Generator().manual_seed(3), "cpu"),
                       sample_mixed((n, k), radius, torch.Generator().manual_seed(3), "cpu"))


@pytest.mark.parametrize("start", ["disc+hexagon", "disc+", "+", "mixed+ mixed", ""])
def test_joined_start_with_an_unknown_part_is_rejected(start):
    with pytest.raises(ValueError, match="start must be one of .*joined by"):
        RendezvousEnv(num_agents=5, start=start)


def test_config_accepts_a_joined_start_and_rejects_a_bad_one():
    from swarm_rl.trainers.config import load_config

    assert load_config(["env.start=mixed+line+dumbbell"]).env.start == "mixed+line+dumbbell"
    with pytest.raises(ValueError, match="config field env.start must be one of .*joined by '\\+'"):
        load_config(["env.start=mixed+hexagon"])
    with pytest.raises(ValueError, match=r"env.mix\[0\]: config field env.start"):
        load_config(["env.mix=[{num_agents: 50, start: line+oval}]"])


def test_patch_pool_is_drawn_from_the_start_family():
    # every point of a line pool lies in a strip of width h, so does every patch of it
    m, k = 60, 8
    env = RendezvousEnv(num_agents=k, batch_size=[64], seed=6, patch_of=m, start="line")
    td = env.reset()
    assert is_connected(td[keys.ADJACENCY]).all()
    strip = math.sqrt(math.pi / 10) * env.disc_radius_for(m)
    assert (_min_width(td[keys.POSITIONS]) <= strip + 1e-4).all()
    disc = RendezvousEnv(num_agents=k, batch_size=[64], seed=6, patch_of=m).reset()
    assert (_min_width(disc[keys.POSITIONS]) > strip).any()


def test_unknown_start_is_rejected_with_the_valid_names():
    with pytest.raises(ValueError, match="start must be one of") as error:
        RendezvousEnv(num_agents=5, start="hexagon")
    assert all(name in str(error.value) for name in START_OPTIONS)
    with pytest.raises(ValueError, match="hexagon"):
        sample_start("hexagon", (2, 3), 1.0, torch.Generator(), "cpu")


def test_cli_env_option_reaches_the_start_family(capsys):
    assert env_options("rendezvous", ["start=ring"]) == {"start": "ring"}
    assert main(["evaluate", "--env", "start=hexagon", "--agents", "4", "--trials", "1", "--no-progress"]) == 2
    assert "square" in capsys.readouterr().err
    assert main(["evaluate", "--task", "particle_assignment", "--env", "start=ring", "--agents", "3",
                 "--trials", "1", "--no-progress"]) == 2
    assert "'start'" in capsys.readouterr().err  # not an option of particle assignment


def test_joining_moves_only_the_stragglers_and_connects_the_swarm():
    gen = torch.Generator().manual_seed(0)
    swarm = sample_disc((1, 400), math.sqrt(40.0), gen, "cpu")
    swarm[0, 7] = torch.tensor([30.0, 0.0])  # far out of everyone's sight
    swarm[0, 8] = torch.tensor([0.0, -31.0])
    joined = join_stragglers(swarm, d_lim=1.0)
    moved = (joined != swarm).any(-1)[0]
    assert moved.nonzero().squeeze(-1).tolist() == [7, 8]
    assert bool(is_connected(visibility(pairwise_squared_distances(joined), 1.0, exclude_self=True))[0])
    for i in (7, 8):  # on the line towards where it was, 0.9 d_lim from its nearest agent
        others = torch.cat([joined[0, :i], joined[0, i + 1:]])
        assert abs(float((others - joined[0, i]).norm(dim=-1).min()) - 0.9) < 1e-5
        assert float(joined[0, i].norm()) < float(swarm[0, i].norm())  # moved inwards


def test_joining_leaves_a_swarm_split_in_large_parts_unchanged():
    gen = torch.Generator().manual_seed(1)
    halves = sample_disc((1, 200), math.sqrt(20.0), gen, "cpu")
    halves[0, 100:] += torch.tensor([50.0, 0.0])  # two components of 100: rejection's job, not joining's
    assert torch.equal(join_stragglers(halves, d_lim=1.0), halves)


def test_large_swarms_joined_after_rejected_draws_start_connected(monkeypatch):
    import swarm_rl.envs._base as base

    monkeypatch.setattr(base, "JOIN_AFTER", 0)  # join from the first draw on
    env = RendezvousEnv(num_agents=2000, batch_size=[2], seed=0, expert_labels=False, neighbours="sparse")
    td = env.reset()
    positions = td[keys.STATE]["positions"]
    from swarm_rl.core.neighbours import is_connected_lists

    assert bool(is_connected_lists(td[keys.AGENTS]["neighbours"]).all())
    assert float(positions.norm(dim=-1).max()) <= env.disc_radius_for(2000) + 1e-4  # still inside the disc
