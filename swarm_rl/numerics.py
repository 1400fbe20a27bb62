"""Which CPU kernels compute a run, pinned so that a run repeats on another x86 machine.

torch picks its vectorised kernels (ATen) and MKL picks its BLAS code path from the CPU's
instruction sets. Two machines of the same kind with different CPUs (AVX2 on one,
AVX-512 on the other) then round differently, and over a training's thousands of updates
the networks drift apart. Measured on one machine (20 batches of the default rendezvous
training, docs/reproducibility.md): switching only ATen's kernels or only MKL's code path
changes every weight; oneDNN's ISA and the run's repetition do not.

:func:`pin` selects the AVX2 kernels of both (``ATEN_CPU_CAPABILITY=avx2``,
``MKL_CBWR=AVX2``, MKL's conditional numerical reproducibility) unless the user set these
variables or ``SWARM_RL_NUMERICS=native``. Both are read when torch runs its first kernel
and its first BLAS call, so ``pin`` must run before that: the CLI calls it first thing.
:func:`describe` records what a run actually used (it goes into every checkpoint).
"""

from __future__ import annotations

import os
import platform

PINNED = {"ATEN_CPU_CAPABILITY": "avx2", "MKL_CBWR": "AVX2"}


def _choices() -> dict[str, str]:
    """The variables :func:`pin` would set in this process's environment now."""
    if os.environ.get("SWARM_RL_NUMERICS", "pinned") == "native":
        return {}
    if platform.machine().lower() not in ("x86_64", "amd64"):
        return {}
    return {name: value for name, value in PINNED.items() if name not in os.environ}


def pin() -> dict[str, str]:
    """Set the pinned kernel choices (on x86-64, without overriding the user's); returns
    the variables it set."""
    chosen = _choices()
    os.environ.update(chosen)
    return chosen


def environment() -> dict[str, str | None]:
    """The kernel variables of this process's environment (``None``: unset)."""
    return {name: os.environ.get(name) for name in PINNED}


def pinned_environment() -> dict[str, str | None]:
    """The kernel variables a fresh process that calls :func:`pin` first computes with."""
    return {**environment(), **_choices()}


def cpu_model() -> str:
    """The CPU's model name (Linux), else what ``platform`` knows."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def describe() -> dict[str, str]:
    """The numerics this process computes with: CPU, ATen kernels, MKL code path, threads."""
    import torch

    return {
        "cpu": cpu_model(),
        "aten_cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "mkl_cbwr": os.environ.get("MKL_CBWR", "unset"),
        "threads": str(torch.get_num_threads()),
    }
