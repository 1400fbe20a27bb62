"""TorchRL specs of a swarm's per-agent entries as one agent's gymnasium space.

A per-agent entry has the spec shape ``[K, *rest]``; one agent's share is ``[*rest]``:

    Binary          -> MultiBinary(rest)          (bool values as int8)
    Categorical(n)  -> Discrete(n)  (rest = [])   MultiDiscrete([n] * rest) otherwise
    Bounded         -> Box(low, high, rest)       (every agent's bounds must be equal)
    Unbounded       -> Box(-inf, inf, rest)       (integer dtypes: the dtype's limits)

Requires ``pip install swarm-rl[pettingzoo]`` (gymnasium).
"""

from __future__ import annotations

import numpy as np
import torch
from gymnasium import spaces
from torchrl.data import Binary, Bounded, Categorical, TensorSpec, Unbounded


def numpy_dtype(dtype: torch.dtype) -> np.dtype:
    """The NumPy dtype of a torch dtype (``torch.float32`` -> ``float32``)."""
    return torch.empty((), dtype=dtype).numpy().dtype


def _unbounded_box(shape: tuple[int, ...], dtype: np.dtype) -> spaces.Box:
    if np.issubdtype(dtype, np.integer):
        low, high = np.iinfo(dtype).min, np.iinfo(dtype).max
    else:
        low, high = -np.inf, np.inf
    return spaces.Box(low=low, high=high, shape=shape, dtype=dtype)


def agent_space(spec: TensorSpec, name: str) -> spaces.Space:
    """One agent's space of a per-agent spec of shape ``[K, *rest]``; ``name`` (the entry's
    key) goes into the error for a spec type without a gymnasium counterpart."""
    rest = tuple(spec.shape[1:])
    if isinstance(spec, Binary):  # before Categorical: Binary is one
        return spaces.MultiBinary(rest[0] if len(rest) == 1 else list(rest))
    if isinstance(spec, Categorical):
        n = spec.space.n
        return spaces.Discrete(n) if not rest else spaces.MultiDiscrete(np.full(rest, n, dtype=np.int64))
    dtype = numpy_dtype(spec.dtype)
    if isinstance(spec, Bounded):
        low, high = spec.space.low, spec.space.high
        if not (torch.equal(low, low[:1].expand_as(low)) and torch.equal(high, high[:1].expand_as(high))):
            raise TypeError(f"{name!r}: the agents' bounds differ, one space cannot hold them")
        low, high = low[0].cpu().numpy(), high[0].cpu().numpy()
        return spaces.Box(low=low.astype(dtype), high=high.astype(dtype), dtype=dtype)
    if isinstance(spec, Unbounded):
        return _unbounded_box(rest, dtype)
    raise TypeError(f"{name!r}: no gymnasium space for a {type(spec).__name__} spec")


def per_agent(values: torch.Tensor, space: spaces.Space) -> list:
    """``values`` [K, *rest] -> K values of one agent each, as ``space`` holds them (NumPy
    arrays of its dtype; a ``Discrete`` space's are NumPy integers)."""
    array = values.detach().cpu().numpy().astype(space.dtype, copy=False)
    return list(array.copy())  # one array per agent, none a view of the env's tensors
