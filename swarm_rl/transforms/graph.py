"""``NeighbourGraph``: the visibility graph, radial bins and bin counts of any swarm.

Given per-agent positions ([*B, K, 2] under ``positions_key``) it writes what the
environments of this package emit: ``("agents", "adjacency")`` [*B, K, K],
``("agents", "neighbour_bins")`` [*B, K, K] (P = not a neighbour) and the counts of
neighbours per bin ``("agents", "observation")`` [*B, K, P]. It runs the same function as
the environments (:func:`swarm_rl.core.geometry.visible_bins`), so on their own positions it
reproduces their output exactly. Two fault models are options: Gaussian noise on the
relative positions each agent measures (then ``("agents", "relative_positions")`` holds the
noisy offsets) and a visibility radius below the one that defines the bins' geometry.
With ``neighbours="sparse"`` it writes the sparse layout instead (neighbour lists
``("agents", "neighbours")`` and ``neighbour_bins`` [*B, K, D], no adjacency; a cell list,
:func:`swarm_rl.core.neighbours.neighbour_view`), as the environments do for large swarms.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import Binary, Bounded, Categorical, Composite, Unbounded
from torchrl.envs import Transform

from swarm_rl import keys
from swarm_rl.core.geometry import (
    bin_counts,
    masked_bins,
    radial_bins,
    relative_positions,
    squared_norm,
    visibility,
    visible_bins,
)
from swarm_rl.core.blocks import RANGE_STEPS, make_blocks
from swarm_rl.core.neighbours import neighbour_view
from swarm_rl.core.records import BinGeometry
from swarm_rl.envs.checks import observation_blocks
from swarm_rl.transforms._specs import agent_count, finite, set_agent_entry


class NeighbourGraph(Transform):
    """Neighbour graph + radial bins + per-bin counts from per-agent positions.

    Keyword Args:
        geometry: the bins' geometry (:class:`~swarm_rl.core.records.BinGeometry`; default
            the package's); its ``d_lim`` is the visibility radius, so a reduced visibility
            is ``dataclasses.replace(geometry, d_lim=r)``.
        positions_key: where the positions [*B, K, 2] are (default ``("state", "positions")``).
        observation_key: where the counts go (default ``("agents", "observation")``).
        noise: standard deviation of the Gaussian noise on every measured offset ``j - i``
            (independent per ordered pair and step; the graph may then be asymmetric).
        seed: seed of the noise generator.
        neighbours: ``"dense"`` (default) or ``"sparse"``: the layout of the graph it writes
            (the env's ``sparse`` attribute says which one an env emits). Observation noise
            needs the dense layout.
        blocks: further observation blocks to append after the counts, as an env with
            ``observe=blocks`` does (:mod:`swarm_rl.core.blocks`), built from the same
            (noisy, or reduced) view: ``agent_ranges`` in steps of ``block_d_lim`` (default
            the geometry's ``d_lim``: give the env's when the view is reduced), and
            ``previous_action`` from ``("state", "previous_action")`` (the env's own, or
            :class:`~swarm_rl.transforms.PreviousAction`'s on an env without it).
    """

    def __init__(
        self,
        *,
        geometry: BinGeometry = BinGeometry(),
        positions_key=keys.POSITIONS,
        observation_key=keys.OBSERVATION,
        noise: float = 0.0,
        seed: int = 0,
        neighbours: str = "dense",
        blocks: tuple[str, ...] = (),
        block_d_lim: float | None = None,
    ):
        if not isinstance(geometry, BinGeometry):
            raise ValueError(f"geometry must be a BinGeometry, got {type(geometry).__name__}")
        if not (isinstance(noise, (int, float)) and noise >= 0):
            raise ValueError(f"noise must be a standard deviation >= 0, got {noise!r}")
        if neighbours not in ("dense", "sparse"):
            raise ValueError(f"neighbours must be 'dense' or 'sparse', got {neighbours!r}")
        self.sparse = neighbours == "sparse"
        if self.sparse and noise > 0:
            raise ValueError("noise (observation noise) needs neighbours='dense'")
        self.blocks = observation_blocks(blocks)
        out_keys = [observation_key, keys.NEIGHBOURS if self.sparse else keys.ADJACENCY, keys.NEIGHBOUR_BINS]
        if noise > 0:
            out_keys.append(keys.RELATIVE_POSITIONS)
        in_keys = [positions_key, *([keys.PREVIOUS_ACTION] if "previous_action" in self.blocks else [])]
        super().__init__(in_keys=in_keys, out_keys=out_keys)
        self.geometry = geometry
        self.d_lim, self.num_bins = geometry.d_lim, geometry.num_bins
        self.block_d_lim = float(block_d_lim) if block_d_lim is not None else self.d_lim
        self.noise = float(noise)
        self.generator = torch.Generator(device="cpu").manual_seed(int(seed))  # CPU draws: alike on every device

    def graph(self, positions: torch.Tensor, previous: torch.Tensor | None = None) -> dict:
        """positions [*B, K, 2] (and the previous actions [*B, K], for that block) -> the
        out-keys' values."""
        observation_key, adjacency_key, bins_key = self.out_keys[:3]
        relative = None
        if self.sparse:
            view = neighbour_view(positions, **self.geometry.as_dict())
            counts, graph, bins = view.counts, view.neighbours, view.bins
        elif self.noise == 0:
            view = visible_bins(positions, **self.geometry.as_dict())
            counts, graph, bins = view.counts, view.visible, view.bins
        else:
            relative = relative_positions(positions)  # [*B, K, K, 2], j seen from i
            draw = torch.randn(relative.shape, generator=self.generator, dtype=relative.dtype, device="cpu")
            relative = relative + self.noise * draw.to(relative.device)
            graph = visibility(squared_norm(relative), self.d_lim, exclude_self=True)
            bins = masked_bins(radial_bins(relative, r_in=self.geometry.r_in, num_sectors=self.geometry.num_sectors),
                               graph, self.num_bins)
            counts = bin_counts(bins, self.num_bins)
        further = make_blocks(self.blocks, positions=positions, graph=graph, bins=bins, previous=previous,
                              d_lim=self.block_d_lim, num_bins=self.num_bins, relative=relative)
        out = {observation_key: torch.cat([counts, *further], dim=-1), adjacency_key: graph, bins_key: bins}
        if relative is not None:
            out[keys.RELATIVE_POSITIONS] = relative
        return out

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        positions = finite(next_tensordict.get(self.in_keys[0]), self.in_keys[0])
        previous = next_tensordict.get(keys.PREVIOUS_ACTION) if "previous_action" in self.blocks else None
        next_tensordict.update(self.graph(positions, previous))
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        if "previous_action" in self.blocks and keys.PREVIOUS_ACTION not in tensordict_reset.keys(True):
            tensordict_reset.set(keys.PREVIOUS_ACTION, tensordict.get(keys.PREVIOUS_ACTION))  # PreviousAction's
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        k = agent_count(observation_spec, self.in_keys[0])
        batch, p = tuple(observation_spec.shape), self.num_bins
        device = observation_spec.device
        observation_key, adjacency_key, bins_key = self.out_keys[:3]
        high = max(k, RANGE_STEPS) if "agent_ranges" in self.blocks else k
        set_agent_entry(observation_spec, observation_key,
                        Bounded(0, high, shape=(*batch, k, p * (1 + len(self.blocks))), dtype=torch.float32,
                                device=device))
        width = -1 if self.sparse else k  # neighbour lists: as wide as the largest degree
        graph = (Categorical(k + 1, shape=(*batch, k, -1), dtype=torch.int64, device=device) if self.sparse
                 else Binary(n=k, shape=(*batch, k, k), dtype=torch.bool, device=device))
        set_agent_entry(observation_spec, adjacency_key, graph)
        set_agent_entry(observation_spec, bins_key,
                        Categorical(p + 1, shape=(*batch, k, width), dtype=torch.int64, device=device))
        if self.noise > 0:
            set_agent_entry(observation_spec, keys.RELATIVE_POSITIONS,
                            Unbounded(shape=(*batch, k, k, 2), dtype=torch.float32, device=device))
        return observation_spec

    def __repr__(self) -> str:
        return (f"{type(self).__name__}({self.geometry}, noise={self.noise}, positions_key={self.in_keys[0]}, "
                f"neighbours={'sparse' if self.sparse else 'dense'!r}, blocks={self.blocks})")
