"""The torch device a run computes on: validated names, and a CPU check for device bugs.

:func:`check_device` turns a user's ``device`` (config field, ``--device``) into a
``torch.device``, with a one-line error when it names no device or one this machine does
not have (``cuda`` without a GPU or without a CUDA build of torch).

:func:`strict_device` is the CPU-only way to find a tensor created without following the
device it should: inside it, every tensor that *swarm-rl's own code* creates with a
factory (``torch.zeros``, ``torch.arange``, ``torch.tensor``, ``torch.rand``, ...) without
an explicit ``device=`` lands on the ``meta`` device (which has shapes but no data), so the
first operation that mixes it with a real tensor, or reads its value, fails loudly. Run
code with ``device="cpu"`` passed explicitly inside it and a forgotten ``device=`` shows up
on a machine without a GPU, where it would otherwise only break on ``cuda``. Only factory
calls made from files of the ``swarm_rl`` package are redirected: torch's and torchrl's
own device-less tensors are not ours to fix, and ``torch.set_default_device("meta")``
sends those to ``meta`` too (torchrl's ``Bounded`` spec checks its bounds with such
tensors, so building an env already fails there: ``Tensor.item() cannot be called on
meta tensors``, before any swarm-rl code could be checked).
"""

from __future__ import annotations

import sys
from pathlib import Path

import torch
from torch.overrides import TorchFunctionMode

PACKAGE_DIR = str(Path(__file__).resolve().parent)
_THIS_FILE = str(Path(__file__).resolve())

FACTORIES = frozenset({
    torch.arange, torch.empty, torch.empty_strided, torch.eye, torch.full, torch.linspace,
    torch.logspace, torch.ones, torch.rand, torch.randint, torch.randn, torch.randperm,
    torch.scalar_tensor, torch.tensor, torch.zeros,
})  # torch.as_tensor of a tensor keeps its device; of a Python value it is torch.tensor


def check_device(name: str, *, field: str = "device") -> torch.device:
    """``"cpu"``, ``"cuda"``, ``"cuda:1"``, ``"mps"`` -> ``torch.device``; a ValueError
    naming ``field`` when the name is no device or this machine cannot compute on it."""
    try:
        device = torch.device(name)
    except (RuntimeError, TypeError):
        raise ValueError(f"{field} must name a torch device such as cpu or cuda, got {name!r}") from None
    if device.type == "cuda":
        if not torch.cuda.is_available():
            why = "this torch has no CUDA support" if torch.version.cuda is None else "no GPU is visible"
            raise ValueError(f"{field} is {name!r} but CUDA is not available ({why}; torch {torch.__version__})")
        if device.index is not None and device.index >= torch.cuda.device_count():
            raise ValueError(f"{field} is {name!r} but only {torch.cuda.device_count()} CUDA device(s) exist")
    elif device.type == "mps":
        if not torch.backends.mps.is_available():
            raise ValueError(f"{field} is {name!r} but MPS is not available on this machine")
    elif device.type != "cpu":
        raise ValueError(f"{field} must be cpu, cuda[:N] or mps, got {name!r}")
    return device


def _from_package(frame) -> bool:
    """The frame runs swarm-rl code (not this file's: nested modes call through it)."""
    name = frame.f_code.co_filename if frame is not None else ""
    return name.startswith(PACKAGE_DIR) and name != _THIS_FILE


def _tensors(value):
    """The tensors among a call's arguments (nested in lists, tuples and dicts)."""
    if isinstance(value, torch.Tensor):
        yield value
    elif isinstance(value, (list, tuple)):
        for item in value:
            yield from _tensors(item)
    elif isinstance(value, dict):
        for item in value.values():
            yield from _tensors(item)


class strict_device(TorchFunctionMode):  # noqa: N801 - used like torch.device(...) as a context
    """Inside ``with strict_device():`` a tensor that swarm-rl code creates without
    ``device=`` is a ``meta`` tensor, and the first torch operation that receives it raises
    a RuntimeError naming the line that created it (a meta tensor has no data: without the
    check, indexing a real tensor with one would return garbage instead of failing). Meta
    tensors of others (``torch.export`` traces with them) pass."""

    def __torch_function__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        ours = next((t for t in _tensors((args, kwargs)) if hasattr(t, "_device_less_at")), None)
        if ours is not None and func is not torch.Tensor.__repr__:  # a traceback may print it
            origin = ours._device_less_at
            name = getattr(func, "__qualname__", None) or getattr(func, "__name__", repr(func))
            raise RuntimeError(f"strict_device: a tensor created without device= at {origin} reached {name}")
        caller = sys._getframe(1)
        device_less = kwargs.get("device") is None and (
            func in FACTORIES or (func is torch.as_tensor and not isinstance(args[0], torch.Tensor))
        )
        if not (device_less and _from_package(caller)):
            return func(*args, **kwargs)
        out = func(*args, **{**kwargs, "device": "meta"})
        where = Path(caller.f_code.co_filename).relative_to(Path(PACKAGE_DIR).parent)
        out._device_less_at = f"{where}:{caller.f_lineno}"
        return out
