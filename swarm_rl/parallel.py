"""Worker processes: how the package starts them, and a pool whose results come back in
input order.

Every worker process (an evaluation pool's, a collector's) starts from a *forkserver*
where the platform has one: a clean server process, started once, that has imported
torch and the package, forks each worker. A worker inherits none of the caller's torch
state, threads or open files (as with ``spawn``) and starts in a fraction of a second
instead of importing everything again. Where there is no forkserver, ``spawn``. Each
process inherits the environment (so the kernel choices of :mod:`swarm_rl.numerics`) and
runs torch with ``threads`` threads, as the caller does, so a job computes there exactly
what it computes here.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed

from swarm_rl import numerics


PRELOAD = ["swarm_rl.trainers.collect", "swarm_rl.evaluation.evaluate"]  # what the forkserver imports once


_forkserver_environment: dict | None = None  # the kernel variables when start_method set the forkserver


def start_method() -> str:
    """The start method of the package's worker processes, made the global one so that
    torchrl's collectors and batched envs (which follow it) start theirs the same way:
    ``forkserver`` (its server importing :data:`PRELOAD` once) in place of ``spawn`` (which
    torchrl sets when it is imported) or of no method, where the platform has it; a
    ``fork`` or ``forkserver`` set before is kept. Its callers start their processes right
    after, so the server starts with the environment of the first call."""
    global _forkserver_environment
    current = multiprocessing.get_start_method(allow_none=True)
    if current not in (None, "spawn") or "forkserver" not in multiprocessing.get_all_start_methods():
        return current or "spawn"
    multiprocessing.set_forkserver_preload(PRELOAD)
    multiprocessing.set_start_method("forkserver", force=True)
    if _forkserver_environment is None:  # the server, once started, keeps its environment
        _forkserver_environment = numerics.environment()
    return "forkserver"


def forks_pinned() -> bool:
    """Whether the package's forkserver (:func:`start_method`) computes with the kernels a
    fresh process that pins them does (:func:`swarm_rl.numerics.pinned_environment`): its
    server imported torch under the environment it started with, so a forked process can no
    longer change them. True in the CLI, which pins before anything starts."""
    return start_method() == "forkserver" and _forkserver_environment == numerics.pinned_environment()


def available_cpus() -> int:
    """The cores this process may run on (its affinity mask where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


POOL_MIN_WORK = 1000  # work units (the caller's own) below which "auto" stays in this process


def worker_count(value: int | str, *, work: int | None = None) -> int:
    """A ``workers`` option: an integer is itself; ``"auto"`` is every available core, or 1
    when the caller's estimate of the ``work`` is below :data:`POOL_MIN_WORK` (the first
    worker process takes seconds to start, longer than small jobs run)."""
    if value != "auto":
        return value
    return 1 if work is not None and work < POOL_MIN_WORK else available_cpus()


def _init_worker(threads: int) -> None:
    import torch

    torch.set_num_threads(threads)


def ordered_map(fn: Callable, items: Sequence, *, workers: int, threads: int = 1,
                cost: Callable | None = None, done: Callable | None = None) -> list:
    """``[fn(item) for item in items]`` on ``min(workers, len(items))`` processes (in this
    process with one). ``fn`` and the items must pickle (module-level functions,
    ``functools.partial`` of them, plain data). ``cost(item)``: larger first, so the
    long jobs do not start last; ``done(item)`` is called here as each job finishes."""
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers!r}")
    if workers == 1 or len(items) <= 1:
        results = []
        for item in items:
            results.append(fn(item))
            if done is not None:
                done(item)
        return results
    order = sorted(range(len(items)), key=lambda i: -cost(items[i])) if cost else range(len(items))
    results: list = [None] * len(items)
    context = multiprocessing.get_context(start_method())
    with ProcessPoolExecutor(max_workers=min(workers, len(items)), mp_context=context,
                             initializer=_init_worker, initargs=(threads,)) as pool:
        futures = {pool.submit(fn, items[i]): i for i in order}
        for future in as_completed(futures):
            results[futures[future]] = future.result()
            if done is not None:
                done(items[futures[future]])
    return results
