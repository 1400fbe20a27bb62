"""The Ray backend: each run a Ray task (``num_cpus`` = its ``train.threads``) on a cluster.

``ray.init(address=ADDR)`` joins a running cluster (``ray start --head`` on one machine,
``ray start --address=HEAD:6379`` on the others), without an address Ray joins the cluster
named by ``RAY_ADDRESS`` or starts one on this machine; a Ray session that the caller
already started is used as it is. Every node needs swarm-rl installed and the sweep's
``--out`` folder on a shared filesystem. A task whose worker dies (a lost node, an
out-of-memory kill) is retried up to ``retries`` times and resumes from the run's last
checkpoint; an error raised by the run itself is not retried.
"""

from __future__ import annotations

from collections.abc import Iterator

from swarm_rl.sweep.local import one_line
from swarm_rl.sweep.run import train_run
from swarm_rl.sweep.spec import Run


def run_ray(runs: list[Run], *, address: str | None, retries: int) -> Iterator[tuple[Run, dict | None, str | None]]:
    """``(run, completion marker, None)`` or ``(run, None, error)`` for each run, as they end."""
    try:
        import ray
    except ImportError:
        raise ValueError("--backend ray needs Ray: pip install 'swarm-rl[ray]'") from None
    started = not ray.is_initialized()
    if started:
        ray.init(address=address, log_to_driver=False)
    try:
        task = ray.remote(train_run)
        refs = {task.options(num_cpus=run.threads, max_retries=retries, name=f"swarm-rl sweep {run.name}").remote(run): run
                for run in runs}
        pending = list(refs)
        while pending:
            (ready,), pending = ray.wait(pending, num_returns=1)
            try:
                yield refs[ready], ray.get(ready), None
            except ray.exceptions.RayTaskError as error:
                yield refs[ready], None, one_line(error.cause if error.cause is not None else error)
            except ray.exceptions.RayError as error:  # the worker died more than ``retries`` times
                yield refs[ready], None, one_line(error)
    finally:
        if started:
            ray.shutdown()
