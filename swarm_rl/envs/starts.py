"""Families of initial swarm shapes, all at the density of the disc start.

Every family is a pure function ``(shape, radius, generator, device) -> [*shape, 2]`` with
``shape = (n, K)``: ``n`` swarms of ``K`` points centred near the origin, drawn through
``generator``. ``radius`` is the radius ``R`` of the disc start of that ``K``
(:meth:`SwarmEnv.disc_radius_for`, ``disc_radius * sqrt(K / 10)``), so the disc's area per
agent is ``pi R^2 / K``. The uniform families spread their points uniformly over a region
of the same area ``A = pi R^2`` (hence the same area per agent); the blob, which is
centre-dense on purpose, has the disc's second moment ``E|x|^2 = R^2 / 2`` instead: a
Gaussian cut at ``1.5 sigma`` (support ``1.11 R``), 1.36 times the disc's density at its
centre and 0.44 times at its rim. A wider cut makes the rim sparser still, and rim agents
out of everyone's sight disconnect the start.

The env keeps only connected starts (rejection sampling), so its starts are these shapes
conditioned on being connected; how often each family draws connected is measured by
``benchmarks/start_connectivity.py`` (docs/guide.md).

The shapes without rotational symmetry are turned by an angle uniform in ``[0, 2 pi)`` per
swarm, since the agents' bins are fixed in the world frame.

    disc       uniform in the disc of radius R (the paper's start)
    square     uniform in a square of side sqrt(pi) R
    rectangle  uniform in a 4:1 rectangle
    line       uniform in a 10:1 strip
    ring       uniform in an annulus whose inner radius is half its outer one
    blob       2-D Gaussian cut at 1.5 sigma, sigma set by the disc's second moment
    cross      uniform in a plus sign of five equal squares
    dumbbell   uniform in two discs of radius rho joined by a 2 rho x rho/2 bridge

``mixed`` draws each swarm's family uniformly among all of these (for training); names
joined by ``+`` draw it uniformly among those listed, ``mixed`` standing for all of them
(``mixed+line+dumbbell``: every family, the line and the dumbbell twice as often, for
training that dwells on the shapes a policy finds hard).

Past a few thousand agents almost every draw leaves some rim agent out of everyone's sight,
so rejection alone stops finding connected starts (a disc of 100,000 agents). A swarm still
unconnected after :data:`JOIN_AFTER` rejected draws, whose largest component misses at most
:data:`JOIN_SHARE` of its agents, is joined instead (:func:`join_stragglers`): each agent
outside that component moves along the line to its nearest member of it until it is
``0.9 d_lim`` away. The shape and its density stay those of the family but for those few
agents; every size and family seen in evaluations so far connects long before that round.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
import torch

from swarm_rl.core.geometry import pairwise_squared_distances, visibility
from swarm_rl.core.cells import radius_pairs
from swarm_rl.core.neighbours import component_labels

JOIN_AFTER = 50  # rejected draws of a swarm before its few stragglers are joined
JOIN_SHARE = 0.01  # at most this share of a swarm's agents outside its largest component


def sample_disc(shape: Sequence[int], radius: float, generator: torch.Generator, device) -> torch.Tensor:
    """Points uniform in a disc of the given radius centred at the origin: [*shape, 2]."""
    r = radius * torch.rand(*shape, generator=generator, device=device).sqrt()
    theta = 2 * math.pi * torch.rand(*shape, generator=generator, device=device)
    return torch.stack([r * theta.cos(), r * theta.sin()], dim=-1)


def _uniform_box(shape, width: float, height: float, generator, device) -> torch.Tensor:
    """Uniform in the centred ``width x height`` box: [*shape, 2]."""
    u = torch.rand(*shape, 2, generator=generator, device=device) - 0.5
    return u * torch.tensor([width, height], device=device)


def _rotated(points: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """Each swarm turned by its own uniform angle: [n, K, 2] -> [n, K, 2]."""
    angle = 2 * math.pi * torch.rand(points.shape[0], generator=generator, device=points.device)
    cos, sin = angle.cos().view(-1, 1), angle.sin().view(-1, 1)  # [n, 1]
    x, y = points[..., 0], points[..., 1]
    return torch.stack([cos * x - sin * y, sin * x + cos * y], dim=-1)


def _pieces(shape, corners: torch.Tensor, sizes: torch.Tensor, generator, device) -> torch.Tensor:
    """Uniform over a union of disjoint boxes (lower corners [Q, 2], sizes [Q, 2]): [*shape, 2].
    A point picks a box with probability proportional to its area, then a point in it."""
    corners, sizes = corners.to(device), sizes.to(device)
    area = sizes.prod(-1)  # [Q]
    piece = torch.multinomial(area, math.prod(shape), replacement=True, generator=generator).view(*shape)
    u = torch.rand(*shape, 2, generator=generator, device=device)
    return corners[piece] + u * sizes[piece]


def sample_square(shape, radius, generator, device) -> torch.Tensor:
    side = math.sqrt(math.pi) * radius  # side^2 = pi R^2
    return _rotated(_uniform_box(shape, side, side, generator, device), generator)


def _sample_strip(aspect: float) -> Callable[..., torch.Tensor]:
    def sample(shape, radius, generator, device) -> torch.Tensor:
        height = math.sqrt(math.pi / aspect) * radius  # aspect * height^2 = pi R^2
        return _rotated(_uniform_box(shape, aspect * height, height, generator, device), generator)

    sample.__doc__ = f"Uniform in a {aspect:g}:1 rectangle of area pi R^2, turned at random."
    return sample


def sample_ring(shape, radius, generator, device) -> torch.Tensor:
    outer = 2 * radius / math.sqrt(3)  # pi (outer^2 - (outer / 2)^2) = pi R^2
    inner = outer / 2
    u = torch.rand(*shape, generator=generator, device=device)
    r = (inner**2 + u * (outer**2 - inner**2)).sqrt()  # uniform in area
    theta = 2 * math.pi * torch.rand(*shape, generator=generator, device=device)
    return torch.stack([r * theta.cos(), r * theta.sin()], dim=-1)


BLOB_CUT = 1.5  # the blob's Gaussian is truncated at BLOB_CUT sigma


def blob_sigma(radius: float) -> float:
    """``sigma`` of the blob: its truncated Gaussian has the disc's ``E|x|^2 = R^2 / 2``.
    For a 2-D Gaussian cut at ``c sigma``, ``E|x|^2 = 2 sigma^2 (1 - (c^2/2) q / (1 - q))``
    with ``q = exp(-c^2 / 2)``."""
    q = math.exp(-(BLOB_CUT**2) / 2)
    second_moment = 2 * (1 - (BLOB_CUT**2 / 2) * q / (1 - q))  # per sigma^2
    return radius / math.sqrt(2 * second_moment)


def sample_blob(shape, radius, generator, device) -> torch.Tensor:
    sigma = blob_sigma(radius)
    mass = 1 - math.exp(-(BLOB_CUT**2) / 2)  # of the untruncated Gaussian inside the cut
    u = torch.rand(*shape, generator=generator, device=device)
    r = sigma * (-2 * torch.log1p(-u * mass)).sqrt()  # inverse CDF of the cut radial law
    theta = 2 * math.pi * torch.rand(*shape, generator=generator, device=device)
    return torch.stack([r * theta.cos(), r * theta.sin()], dim=-1)


def sample_cross(shape, radius, generator, device) -> torch.Tensor:
    a = math.sqrt(math.pi / 5) * radius  # five a x a squares
    corners = a * torch.tensor([[-0.5, -0.5], [0.5, -0.5], [-1.5, -0.5], [-0.5, 0.5], [-0.5, -1.5]], device=device)
    sizes = torch.full((5, 2), a, device=device)
    return _rotated(_pieces(shape, corners, sizes, generator, device), generator)


def sample_dumbbell(shape, radius, generator, device) -> torch.Tensor:
    # two discs of radius rho centred at x = -+2 rho and the bridge [-rho, rho] x [-rho/4, rho/4]
    rho = radius * math.sqrt(math.pi / (2 * math.pi + 1))  # 2 pi rho^2 + rho^2 = pi R^2
    bridge_share = 1 / (2 * math.pi + 1)
    on_bridge = torch.rand(*shape, generator=generator, device=device) < bridge_share
    bridge = _uniform_box(shape, 2 * rho, rho / 2, generator, device)
    side = torch.randint(2, shape, generator=generator, device=device) * 2 - 1  # -1 or +1
    lobes = sample_disc(shape, rho, generator, device)
    lobes[..., 0] += 2 * rho * side
    return _rotated(torch.where(on_bridge.unsqueeze(-1), bridge, lobes), generator)


START_SAMPLERS: dict[str, Callable[..., torch.Tensor]] = {
    "disc": sample_disc,
    "square": sample_square,
    "rectangle": _sample_strip(4.0),
    "line": _sample_strip(10.0),
    "ring": sample_ring,
    "blob": sample_blob,
    "cross": sample_cross,
    "dumbbell": sample_dumbbell,
}
START_FAMILIES: tuple[str, ...] = tuple(START_SAMPLERS)
START_OPTIONS: tuple[str, ...] = (*START_FAMILIES, "mixed")  # what an env's ``start`` accepts


def sample_mixed(shape, radius, generator, device, families: Sequence[str] = START_FAMILIES) -> torch.Tensor:
    """Each swarm from a family drawn uniformly among ``families`` (default
    :data:`START_FAMILIES`; a name listed twice is drawn twice as often)."""
    n, k = shape
    names = list(dict.fromkeys(families))  # each family once, in the order first listed
    listed = torch.tensor([names.index(name) for name in families], device=device)
    family = listed[torch.randint(len(families), (n,), generator=generator, device=device)]
    out = torch.empty(n, k, 2, device=device)
    for index, name in enumerate(names):
        rows = (family == index).nonzero().squeeze(-1)
        if len(rows):
            out[rows] = START_SAMPLERS[name]((len(rows), k), radius, generator, device)
    return out


def sample_patch(
    pool: torch.Tensor, size: int, d_lim: float, generator: torch.Generator
) -> torch.Tensor:
    """A random connected patch of ``size`` points out of each swarm of ``pool``.

    Grown from a random point by adding, one at a time, a point seen (within ``d_lim``)
    from the patch, chosen with probability proportional to the number of patch points
    that see it; where the pool has no such point left a random one is taken (the patch
    is then disconnected, which a start check rejects).

    pool [n, M, 2] -> [n, size, 2], centred at the origin.
    """
    n, m, _ = pool.shape
    if not 1 <= size <= m:
        raise ValueError(f"the patch size must lie in [1, {m}], got {size}")
    sees = visibility(pairwise_squared_distances(pool), d_lim, exclude_self=True).float()  # [n, M, M]
    rows = torch.arange(n, device=pool.device)
    pick = torch.randint(m, (n,), generator=generator, device=pool.device)
    chosen = torch.zeros(n, m, dtype=torch.bool, device=pool.device)
    seen_by = torch.zeros(n, m, device=pool.device)  # patch points that see each pool point
    order = []
    for _ in range(size - 1):
        chosen[rows, pick] = True
        seen_by += sees[rows, pick]
        order.append(pick)
        weight = seen_by.masked_fill(chosen, 0.0)  # [n, M]
        stranded = weight.sum(-1) == 0
        weight[stranded] = (~chosen[stranded]).float()
        pick = torch.multinomial(weight, 1, generator=generator).squeeze(-1)
    order.append(pick)
    patch = pool[rows.unsqueeze(-1), torch.stack(order, -1)]  # [n, size, 2]
    return patch - patch.mean(-2, keepdim=True)


def start_families(start: str) -> tuple[str, ...]:
    """The families a ``start`` draws from, one per swarm: a family's name, ``mixed`` (all
    of :data:`START_FAMILIES`), or these joined by ``+`` (``mixed+line``: every family,
    the line twice as often); a ValueError naming the options otherwise."""
    parts = start.split("+") if isinstance(start, str) else [None]
    if any(part not in START_OPTIONS for part in parts):
        raise ValueError(f"start must be one of {', '.join(START_OPTIONS)}, or these joined by '+' "
                         f"(mixed+line); got {start!r}")
    return tuple(name for part in parts for name in (START_FAMILIES if part == "mixed" else (part,)))


def check_start(start: str) -> str:
    """``start`` if :func:`start_families` accepts it; a ValueError listing the options otherwise."""
    start_families(start)
    return start


def sample_start(start: str, shape: Sequence[int], radius: float, generator: torch.Generator,
                 device) -> torch.Tensor:
    """``n`` swarms of ``K`` points of family ``start`` (``mixed``, or families joined by
    ``+``: one drawn per swarm): shape (n, K) -> [n, K, 2]."""
    families = start_families(start)
    if start in START_SAMPLERS:
        return START_SAMPLERS[start](tuple(shape), radius, generator, device)
    return sample_mixed(tuple(shape), radius, generator, device, families)


def check_patch_of(patch_of: int, num_agents: int) -> int:
    """``patch_of`` if it is 0 or an integer above ``num_agents``; a ValueError otherwise."""
    if not (isinstance(patch_of, int) and (patch_of == 0 or patch_of > num_agents)):
        raise ValueError(f"patch_of must be 0 or an integer > num_agents ({num_agents}), got {patch_of!r}")
    return patch_of


def sample_swarm(start: str, n: int, k: int, *, patch_of: int, radius_for: Callable[[int], float], d_lim: float,
                 generator: torch.Generator, device) -> torch.Tensor:
    """``n`` starts of ``K`` agents of family ``start``: the whole ``K``-agent shape, or with
    ``patch_of = M > K`` a connected patch of an ``M``-agent one (:func:`sample_patch`);
    ``radius_for(K)`` is the disc radius of ``K`` agents at the starts' density. -> [n, K, 2]"""
    if patch_of:
        pool = sample_start(start, (n, patch_of), radius_for(patch_of), generator, device)
        return sample_patch(pool, k, d_lim, generator)
    return sample_start(start, (n, k), radius_for(k), generator, device)


def join_stragglers(positions: torch.Tensor, d_lim: float, *, max_share: float = JOIN_SHARE) -> torch.Tensor:
    """Swarms whose visibility graph misses at most ``max_share`` of the agents from its
    largest component, with each of those agents moved towards its nearest member of the
    component to ``0.9 d_lim`` from it (so the swarm is connected); other swarms unchanged.

    positions [n, K, 2] -> [n, K, 2]
    """
    from scipy.spatial import cKDTree

    n, k, _ = positions.shape
    pairs = radius_pairs(positions, radius=d_lim)
    labels = component_labels(pairs, batch=(n,), num_agents=k).cpu().numpy()
    out = positions.detach().cpu().double().numpy().copy()
    for s in range(n):
        counts = np.bincount(labels[s] - labels[s].min())
        largest = counts.argmax() + labels[s].min()
        outside = (labels[s] != largest).nonzero()[0]
        if not 0 < len(outside) <= max_share * k:
            continue
        members = out[s, labels[s] == largest]
        _, nearest = cKDTree(members).query(out[s, outside])
        anchor = members[nearest]
        away = out[s, outside] - anchor
        out[s, outside] = anchor + 0.9 * d_lim * away / np.linalg.norm(away, axis=-1, keepdims=True)
    return torch.from_numpy(out).to(positions.dtype).to(positions.device)
