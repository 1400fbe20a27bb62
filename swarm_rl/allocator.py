"""Keep the memory one step frees for the next step, instead of faulting it back in.

A step of many swarms allocates tensors of a few MiB (edge lists, neighbour lists) and
frees them again. glibc's ``malloc`` hands such blocks back to the operating system: a
block above its mmap threshold is unmapped when freed, and the heap's free top is trimmed
past its trim threshold. The next step's tensors of the same size then fault every page in
afresh and the kernel zeroes each, which costs a tenth or more of a large swarm's step
(``benchmarks/env_throughput.py --malloc system`` against the default measures it).

:func:`keep_freed_memory` raises both thresholds: in this process with ``mallopt``, and in
the processes it starts (collector workers) through ``MALLOC_MMAP_THRESHOLD_`` and
``MALLOC_TRIM_THRESHOLD_``, which glibc reads at start-up. Blocks up to 32 MiB (glibc's
largest mmap threshold) then come from the heap, and up to 1 GiB of freed heap stays
mapped, so the resident memory stays near its peak instead of shrinking between steps. It
leaves other C libraries and platforms alone, and a process whose user set either variable
or ``SWARM_RL_MALLOC=system``. The CLI calls it first thing, beside
:func:`swarm_rl.numerics.pin`.
"""

from __future__ import annotations

import ctypes
import os
import sys

MMAP_THRESHOLD = 32 << 20  # glibc's largest (HEAP_MAX_SIZE / 2 on 64-bit)
TRIM_THRESHOLD = 1 << 30
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # mallopt parameters (malloc.h)
VARIABLES = {"MALLOC_MMAP_THRESHOLD_": MMAP_THRESHOLD, "MALLOC_TRIM_THRESHOLD_": TRIM_THRESHOLD}


def _glibc() -> ctypes.CDLL | None:
    """This process's glibc, or ``None`` (another platform or C library)."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(None)
        libc.gnu_get_libc_version.restype = ctypes.c_char_p
        libc.gnu_get_libc_version()
    except (OSError, AttributeError):  # musl and others have no gnu_get_libc_version
        return None
    return libc


def keep_freed_memory() -> bool:
    """Raise glibc's mmap and trim thresholds in this process and its children; returns
    whether this process's thresholds were set (False: not glibc, or left to the user)."""
    if os.environ.get("SWARM_RL_MALLOC", "keep") == "system" or any(name in os.environ for name in VARIABLES):
        return False
    libc = _glibc()
    if libc is None:
        return False
    ok = bool(libc.mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(libc.mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD))
    if ok:
        os.environ.update({name: str(value) for name, value in VARIABLES.items()})
    return ok
