"""Validation of what the environments are given, each error naming the field."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch

from swarm_rl import keys
from swarm_rl.core.blocks import BLOCKS


def positive(name: str, value: float) -> float:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return float(value)


def non_negative(name: str, value: float) -> float:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    return float(value)


def block_names(names) -> tuple[str, ...]:
    """Distinct block names from a list or tuple, or from one comma-separated string (as a
    command line gives it); which names exist is the env's to say (:func:`observation_blocks`)."""
    if isinstance(names, str):
        names = [name.strip() for name in names.split(",") if name.strip()]
    if not isinstance(names, Sequence) or not all(isinstance(name, str) for name in names):
        raise ValueError(f"observe must be a list of block names, got {names!r}")
    if len(set(names)) != len(names):
        raise ValueError(f"observe must list distinct blocks, got {list(names)!r}")
    return tuple(names)


def observation_blocks(names, task_blocks=()) -> tuple[str, ...]:
    """``observe``: distinct names of :data:`swarm_rl.core.blocks.BLOCKS` or of the task's own
    optional blocks ``task_blocks`` (:func:`block_names` reads them)."""
    known = (*BLOCKS, *task_blocks)
    try:
        given = block_names(names)
    except ValueError:
        given = None
    if given is None or any(name not in known for name in given):
        raise ValueError(f"observe must list distinct blocks among {', '.join(known)}, got {names!r}")
    return given


def batch_size(size: int | Sequence[int] | torch.Size) -> torch.Size:
    size = torch.Size([size] if isinstance(size, int) else size)
    if len(size) != 1 or size[0] < 1:
        raise ValueError(f"batch_size must be [B] with B >= 1, got {list(size)}")
    return size


def checked_action(action: torch.Tensor | None, *, shape: tuple[int, ...], num_bins: int) -> torch.Tensor:
    """``("agents", "action")``: integer bin indices of the given shape, in ``[0, P)``."""
    key = keys.ACTION
    if action is None:
        raise ValueError(f"step() needs the action {key!r}")
    if action.shape != shape:
        raise ValueError(f"{key!r} must have shape {list(shape)}, got {list(action.shape)}")
    if action.is_floating_point() or action.is_complex() or action.dtype == torch.bool:
        raise ValueError(f"{key!r} must hold integer bin indices, got dtype {action.dtype}")
    if ((action < 0) | (action >= num_bins)).any():
        raise ValueError(
            f"{key!r} must lie in [0, {num_bins}), got values in [{int(action.min())}, {int(action.max())}]"
        )
    return action.long()


def checked_failures(
    failure_step: torch.Tensor | None, *, shape: tuple[int, ...], supported: bool, task: str
) -> torch.Tensor | None:
    """``("agents", "failure_step")`` when given: [B, K] integer steps, for a task that has failures."""
    if failure_step is None:
        return None
    key = keys.FAILURE_STEP
    if not supported:
        raise ValueError(f"{key!r}: agent failures are not defined for the {task} task")
    if failure_step.shape != shape:
        raise ValueError(f"{key!r} must have shape {list(shape)}, got {list(failure_step.shape)}")
    return failure_step


def given_states(tensordict, rows: torch.Tensor, specs: dict, *, batch_size, device):
    """The states passed to ``reset(td, set_state=True)`` for ``rows``, one entry per state
    spec (unbatched ``specs``; velocities default to rest), each checked for its shape,
    dtype and finite values."""
    from tensordict import TensorDict

    out = {}
    for name, spec in specs.items():
        key, shape = (keys.STATE, name), (*batch_size, *spec.shape)
        value = tensordict.get(key, None)
        if value is None:
            if name != "velocities":
                raise ValueError(f"reset(set_state=True) needs {key!r} in the tensordict")
            value = torch.zeros(shape, device=device)
        value = torch.as_tensor(value, device=device)
        if value.shape != shape:
            raise ValueError(f"{key!r} must have shape {list(shape)}, got {list(value.shape)}")
        if spec.dtype == torch.bool:
            if value.dtype != torch.bool:
                raise ValueError(f"{key!r} must be a bool tensor, got dtype {value.dtype}")
        else:
            value = value.to(spec.dtype)
            if not torch.isfinite(value).all():
                raise ValueError(f"{key!r} contains NaN or inf")
        out[name] = value[rows]
    return TensorDict(out, batch_size=[len(rows)], device=device)
