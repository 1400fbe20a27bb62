"""The local backend: the runs in a pool of processes on this machine."""

from __future__ import annotations

import multiprocessing
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed

from swarm_rl.parallel import forks_pinned
from swarm_rl.sweep.run import train_run
from swarm_rl.sweep.spec import Run


def one_line(error: BaseException) -> str:
    lines = str(error).strip().splitlines()
    return f"{type(error).__name__}: {lines[0] if lines else ''}"


def _start_process() -> None:
    """Each pool process: the pinned kernels (before torch's first one), the CLI's allocator
    settings and one torch thread."""
    from swarm_rl import allocator, numerics

    numerics.pin()
    allocator.keep_freed_memory()
    import torch

    torch.set_num_threads(1)


def run_local(runs: list[Run], *, jobs: int) -> Iterator[tuple[Run, dict | None, str | None]]:
    """``(run, completion marker, None)`` or ``(run, None, error)`` for each run, as they end,
    from ``jobs`` processes, each computing with the kernels ``swarm-rl train`` pins before
    torch runs any: forked from the package's forkserver where that computes with them (as
    in the CLI, :func:`swarm_rl.parallel.forks_pinned`), else fresh interpreters (spawn) that
    pin them first, whatever this process imported."""
    context = multiprocessing.get_context("forkserver" if forks_pinned() else "spawn")
    with ProcessPoolExecutor(max_workers=min(jobs, len(runs)), mp_context=context, initializer=_start_process) as pool:
        futures = {pool.submit(train_run, run): run for run in runs}
        for future in as_completed(futures):
            try:
                yield futures[future], future.result(), None
            except Exception as error:  # noqa: BLE001 - a failed run is reported, the others go on
                yield futures[future], None, one_line(error)
