"""Spec helpers shared by the transforms: per-agent entries under a group of any env."""

from __future__ import annotations

import torch
from torchrl.data import Composite, TensorSpec


def agent_count(spec: Composite, positions_key) -> int:
    """``K`` read from the positions entry ([*B, K, 2]) of an observation spec."""
    if positions_key not in spec.keys(True, True):
        raise KeyError(f"positions_key {positions_key!r} is not in the env's observation spec")
    shape = spec[positions_key].shape
    if len(shape) < 2 or shape[-1] != 2:
        raise ValueError(f"positions_key {positions_key!r} must have shape [..., K, 2], got {list(shape)}")
    return shape[-2]


def set_agent_entry(spec: Composite, key, leaf: TensorSpec) -> None:
    """Put ``leaf`` (batched, [*B, K, ...]) at ``key``, creating its group as [*B, K] if needed."""
    if isinstance(key, tuple) and len(key) > 1 and key[:-1] not in spec.keys(True):
        group_shape = leaf.shape[: len(spec.shape) + 1]
        spec[key[:-1]] = Composite(shape=group_shape, device=spec.device)
    spec[key] = leaf


def finite(tensor: torch.Tensor, key) -> torch.Tensor:
    """``tensor`` checked to be finite, with a clear error naming ``key``."""
    if not torch.isfinite(tensor).all():
        raise ValueError(f"{key!r} contains NaN or inf")
    return tensor


def keep_unreset(fresh: torch.Tensor, previous: torch.Tensor | None, reset: torch.Tensor | None) -> torch.Tensor:
    """A per-agent entry [*B, K] after a reset: ``fresh`` in the rows being reset, ``previous``
    in the others (a partial reset, ``reset`` [*B, 1] bool); ``fresh`` when either is missing."""
    if previous is None or reset is None:
        return fresh
    return torch.where(reset.reshape(*fresh.shape[:-1], 1), fresh, previous)
