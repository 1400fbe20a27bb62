"""Run a sweep: skip the finished runs, execute the others on a backend, write the summary."""

from __future__ import annotations

import csv
import time
from pathlib import Path

from swarm_rl.sweep.run import record, state
from swarm_rl.sweep.spec import Run

BACKENDS = ("local", "ray")


def execute(runs: list[Run], *, backend: str, jobs: int | None, address: str | None, retries: int):
    """The backend's ``(run, marker, error)`` iterator over ``runs``."""
    if backend == "local":
        from swarm_rl.parallel import available_cpus
        from swarm_rl.sweep.local import run_local

        return run_local(runs, jobs=jobs or available_cpus())
    from swarm_rl.sweep.ray_backend import run_ray

    return run_ray(runs, address=address, retries=retries)


def run_sweep(runs: list[Run], out: str | Path, *, backend: str = "local", jobs: int | None = None,
              address: str | None = None, retries: int = 3, log=print) -> dict:
    """Train every run of ``runs`` not finished yet; ``OUT/summary.csv`` lists them all.

    Returns ``summary`` (its path), ``results`` (run name -> completion marker), ``errors``
    (run name -> one line) and ``wall_s``.
    """
    if backend not in BACKENDS:
        raise ValueError(f"unknown sweep backend {backend!r}; choose from {', '.join(BACKENDS)}")
    if jobs is not None and jobs < 1:
        raise ValueError(f"--jobs must be >= 1, got {jobs}")
    if retries < 0:
        raise ValueError(f"--retries must be >= 0, got {retries}")
    t0 = time.perf_counter()
    states = {run.name: state(run) for run in runs}  # a foreign folder stops the sweep before any run
    results = {run.name: record(run) for run in runs if states[run.name] == "done"}
    pending = [run for run in runs if states[run.name] != "done"]
    resume = sum(states[r.name] == "resume" for r in pending)
    log(f"sweep: {len(runs)} runs: {len(results)} done already, {resume} to resume, "
        f"{len(pending) - resume} to start ({backend} backend)")
    errors = {}
    if pending:
        for count, (run, done, error) in enumerate(execute(pending, backend=backend, jobs=jobs, address=address,
                                                           retries=retries), 1):
            if error is None:
                results[run.name] = done
                how = f" (resumed from batch {done['resumed_from']})" if done["resumed_from"] else ""
                log(f"sweep: [{count}/{len(pending)}] {run.name} done in {done['wall_s']:.0f} s{how}")
            else:
                errors[run.name] = error
                log(f"sweep: [{count}/{len(pending)}] {run.name} failed: {error} (see {run.out_dir / 'train.log'})")
    summary = write_summary(runs, results, errors, Path(out) / "summary.csv")
    wall = time.perf_counter() - t0
    log(f"sweep: {len(results)} of {len(runs)} runs done, {len(errors)} failed, {wall:.0f} s; wrote {summary}")
    return {"summary": summary, "results": results, "errors": errors, "wall_s": wall}


def write_summary(runs: list[Run], results: dict, errors: dict, path: Path) -> Path:
    """One row per run: its axis values, status, attempts, wall time, the learned policy's
    convergence rate and mean time at each final K, its table and policy files."""
    ks = sorted({row["num_agents"] for done in results.values() for row in done["learned"]})
    axes = list(runs[0].values) if runs else []
    columns = ["run", *axes, "status", "attempt", "resumed_from", "wall_s",
               *(f"{m}_K{k}" for k in ks for m in ("cr", "t")), "table", "policy", "error"]
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns)
        writer.writeheader()
        for run in runs:
            row = {"run": run.name, **run.values}
            done = results.get(run.name)
            if done is None:
                row.update(status="failed" if run.name in errors else "not run", error=errors.get(run.name, ""))
            else:
                row.update(status="done", **{k: done[k] for k in ("attempt", "resumed_from", "wall_s", "table", "policy")})
                for r in done["learned"]:
                    row[f"cr_K{r['num_agents']}"] = r["convergence_rate"]
                    row[f"t_K{r['num_agents']}"] = r["mean_time"]
            writer.writerow(row)
    return path
