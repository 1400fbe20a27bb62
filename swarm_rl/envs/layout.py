"""The graph layouts of a :class:`~swarm_rl.envs.SwarmEnv`: the agents' graph as dense
``[K, K]`` tensors or as neighbour lists (``env.sparse``), and what the sparse layout needs
for partial resets. A task never reads the layout: it gets an :class:`AgentsView`."""

from __future__ import annotations

from typing import NamedTuple

import torch
from tensordict import TensorDict

from swarm_rl import keys
from swarm_rl.core.geometry import is_connected, visible_bins
from swarm_rl.core.neighbours import is_connected_lists, neighbour_view, widen_lists


class AgentsView(NamedTuple):
    """What every agent sees of the others, in the env's layout (:attr:`SwarmEnv.sparse`)."""

    counts: torch.Tensor  # [n, K, P] float32, visible neighbours per bin
    graph: torch.Tensor  # [n, K, K] bool adjacency, or [n, K, D] int64 neighbour lists padded with K
    bins: torch.Tensor  # the bin of each entry of graph, P where unseen or padding


class GraphLayout:
    """The layout methods of :class:`~swarm_rl.envs.SwarmEnv` (which sets ``sparse``)."""

    @property
    def graph_key(self) -> tuple[str, str]:
        """Where the agents' graph sits in this env's output: :data:`~swarm_rl.keys.ADJACENCY`
        (dense layout) or :data:`~swarm_rl.keys.NEIGHBOURS` (sparse). A law that reads the
        graph takes it from here."""
        return keys.NEIGHBOURS if self.sparse else keys.ADJACENCY

    def _agents_view(self, positions: torch.Tensor) -> AgentsView:
        """The agents' graph of [n, K, 2] positions in the env's layout."""
        if self.sparse:
            view = neighbour_view(positions, **self.geometry.as_dict())
            return AgentsView(view.counts, view.neighbours, view.bins)
        view = visible_bins(positions, **self.geometry.as_dict())
        return AgentsView(view.counts, view.visible, view.bins)

    def _connected(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        """[n] bool: is the agents' graph of each observed state connected (either layout)?"""
        return is_connected_lists(obs["neighbours"]) if self.sparse else is_connected(obs["adjacency"])

    def _draw_next_starts(self, out: TensorDict) -> TensorDict:
        """Sparse layout: draw the next starts of the episodes that are done now and pad this
        output's neighbour lists to their width too. TorchRL merges a partial reset's rows
        into the step's output, which needs one list width, and the width of a start is only
        known once it is drawn. The draws are those the reset would make, in the same order,
        so both layouts see the same starts; the reset then uses them."""
        rows = out["done"].reshape(-1).nonzero().squeeze(-1)
        if not len(rows):
            return out
        if self._pending is None or not torch.equal(self._pending[0], rows):
            fresh = self._sample_valid(len(rows))
            self._pending = (rows, fresh, self._observe(fresh)["neighbours"].shape[-1])
        return self._widened(out, width=self._pending[2])[0]

    def _widened(self, *outputs: TensorDict, width: int = 0) -> list[TensorDict]:
        """The outputs with their neighbour lists padded to the widest of them (or ``width``)."""
        width = max(width, *(out[keys.NEIGHBOURS].shape[-1] for out in outputs))
        widened = []
        for out in outputs:
            lists = widen_lists(out[keys.NEIGHBOURS], out[keys.NEIGHBOUR_BINS], width=width,
                                num_agents=self.num_agents, num_bins=self.num_bins)
            widened.append(out.update(dict(zip((keys.NEIGHBOURS, keys.NEIGHBOUR_BINS), lists))))
        return widened
