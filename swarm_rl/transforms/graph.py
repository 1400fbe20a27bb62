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
from swarm_rl.core.neighbours import neighbour_view
from swarm_rl.core.records import BinGeometry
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
        out_keys = [observation_key, keys.NEIGHBOURS if self.sparse else keys.ADJACENCY, keys.NEIGHBOUR_BINS]
        if noise > 0:
            out_keys.append(keys.RELATIVE_POSITIONS)
        super().__init__(in_keys=[positions_key], out_keys=out_keys)
        self.geometry = geometry
        self.d_lim, self.num_bins = geometry.d_lim, geometry.num_bins
        self.noise = float(noise)
        self.generator = torch.Generator(device="cpu").manual_seed(int(seed))  # CPU draws: alike on every device

    def graph(self, positions: torch.Tensor) -> dict:
        """positions [*B, K, 2] -> the out-keys' values."""
        observation_key, adjacency_key, bins_key = self.out_keys[:3]
        if self.sparse:
            view = neighbour_view(positions, **self.geometry.as_dict())
            return {observation_key: view.counts, adjacency_key: view.neighbours, bins_key: view.bins}
        if self.noise == 0:
            view = visible_bins(positions, **self.geometry.as_dict())
            return {observation_key: view.counts, adjacency_key: view.visible, bins_key: view.bins}
        relative = relative_positions(positions)  # [*B, K, K, 2], j seen from i
        draw = torch.randn(relative.shape, generator=self.generator, dtype=relative.dtype, device="cpu")
        relative = relative + self.noise * draw.to(relative.device)
        visible = visibility(squared_norm(relative), self.d_lim, exclude_self=True)
        bins = masked_bins(radial_bins(relative, r_in=self.geometry.r_in, num_sectors=self.geometry.num_sectors),
                           visible, self.num_bins)
        return {
            observation_key: bin_counts(bins, self.num_bins),
            adjacency_key: visible,
            bins_key: bins,
            keys.RELATIVE_POSITIONS: relative,
        }

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        positions = finite(next_tensordict.get(self.in_keys[0]), self.in_keys[0])
        next_tensordict.update(self.graph(positions))
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        k = agent_count(observation_spec, self.in_keys[0])
        batch, p = tuple(observation_spec.shape), self.num_bins
        device = observation_spec.device
        observation_key, adjacency_key, bins_key = self.out_keys[:3]
        set_agent_entry(observation_spec, observation_key,
                        Bounded(0, k, shape=(*batch, k, p), dtype=torch.float32, device=device))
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
                f"neighbours={'sparse' if self.sparse else 'dense'!r})")
