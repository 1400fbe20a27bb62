"""Measure policies on a task across swarm sizes, with paired initial states."""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Iterable, Sequence
from functools import partial
from pathlib import Path

import torch
from tqdm.auto import tqdm

from swarm_rl.tasks import make_env
from swarm_rl.evaluation.episodes import run_episodes
from swarm_rl.evaluation.hold import Hold, hold_outcome, summarize_hold
from swarm_rl.parallel import ordered_map, worker_count

COLUMNS = (
    "task", "policy", "num_agents", "trials", "successes", "convergence_rate",
    "mean_time", "std_time", "median_time", "ci95_time", "p95_time",
    "hold_rate", "met_rate", "median_drift", "max_drift",
    "shield_pct", "guard_pct", "lost_start_links",
)
WRAPPER_COLUMNS = {"shield": "shield_pct", "guard": "guard_pct"}  # wrapper -> its column


def summarize(times: torch.Tensor, hold: Hold | None = None) -> dict[str, float | int]:
    """Statistics of one (task, policy, K) cell; failures (NaN) count against the
    convergence rate (in percent) and are excluded from the time statistics (in steps),
    except ``p95_time``: the first time by which 95% of all trials had reached the goal
    (nearest rank; failures count as never, so it is NaN when more than 5% failed).
    ``hold``: the cell's hold window, if one was run (:func:`~swarm_rl.evaluation.hold.summarize_hold`)."""
    ok = times[~times.isnan()].double()
    n = len(ok)
    rank = math.ceil(0.95 * len(times))  # trials that must have converged
    p95 = ok.sort().values[rank - 1].item() if n >= rank else math.nan
    std = ok.std().item() if n > 1 else (0.0 if n == 1 else math.nan)
    return {
        "trials": len(times),
        "successes": n,
        "convergence_rate": 100.0 * n / len(times),
        "mean_time": ok.mean().item() if n else math.nan,
        "std_time": std,
        "median_time": ok.median().item() if n else math.nan,
        "ci95_time": 1.96 * std / math.sqrt(n) if n > 1 else math.nan,
        "p95_time": p95,
        **summarize_hold(hold),
    }


def summarize_wrappers(episodes) -> dict[str, float | int]:
    """How much the wrappers steered a cell: ``shield_pct``, ``guard_pct``, the percentage of
    agent-steps up to each trial's goal in which that wrapper replaced the action it was
    handed (NaN for a policy without it), and ``lost_start_links``, the links of the start
    that broke at some step (summed over the trials)."""
    total = int(episodes.agent_steps.sum())
    out = {column: math.nan for column in WRAPPER_COLUMNS.values()}
    for name, changed in episodes.changed.items():
        out[WRAPPER_COLUMNS[name]] = 100.0 * int(changed.sum()) / total if total else math.nan
    out["lost_start_links"] = int(episodes.lost_links.sum())
    return out


def evaluate(
    *,
    task: str = "rendezvous",
    policies: Sequence[str] = ("centralized", "circumcenter", "averaging"),
    agents: Iterable[int] = (10, 20, 50, 100),
    trials: int = 25,
    seed: int = 0,
    env_kwargs: dict | None = None,
    make_policy=None,
    deterministic: bool = True,
    faults=None,
    hold_steps: int = 0,
    drift_limit: float | None = None,
    device: torch.device | str = "cpu",
    workers: int | str = 1,
    progress: bool = True,
) -> list[dict]:
    """One row per (policy, K): every policy starts from the same ``trials`` initial
    states for a given ``K`` (the environment is rebuilt with the same seed).

    Args:
        task: ``rendezvous`` or ``particle_assignment``.
        policies: names understood by ``make_policy(name, env)``.
        agents: swarm sizes ``K``.
        trials: episodes per cell, simulated as one batch.
        seed: seed of the initial states.
        env_kwargs: further task parameters passed to the environment.
        make_policy: policy factory ``(name, env) -> policy`` (default: laws by name and
            checkpoint files by path, :func:`swarm_rl.evaluation.policies.resolve_policy`).
        deterministic: learned policies take their most likely action; with ``False``
            they sample it (the global torch RNG is seeded with ``seed`` for every cell).
        faults: a :class:`~swarm_rl.transforms.Faults` applied to every cell (its random
            draws seeded with ``seed``, so every policy meets the same faults); ``make_policy``
            then also receives ``channel=``.
        hold_steps: ``N > 0`` simulates every trial that reached its goal ``N`` steps
            further with the same policy and reports whether it held there
            (:mod:`swarm_rl.evaluation.hold`): ``hold_rate``, ``met_rate``,
            ``median_drift``, ``max_drift`` (NaN with the default 0). A trial's window may run past the
            env's horizon (goal times still count up to the horizon only).
        drift_limit: how far the centroid may move in the window of a trial that held
            (default ``0.5 * d_lim``).
        device: torch device of the environments and of the policies built for them (a
            checkpoint's network is moved to it); the results come back on the CPU.
        workers: cells run side by side on this many processes (:mod:`swarm_rl.parallel`;
            ``"auto"``: every core, or this process alone for a small evaluation,
            each with this process's torch thread count), the largest ``K`` first; every
            cell builds its own env and policy from the same seeds, so the rows are those of
            the serial run (``workers=1``), bit for bit. ``make_policy`` and ``faults`` must
            then pickle (a module-level function or a picklable object, not a closure).
        progress: show a progress bar.
    """
    from swarm_rl.evaluation.policies import policy_observation

    if make_policy is None:
        from swarm_rl.evaluation.policies import resolve_policy as make_policy
    if not isinstance(trials, int) or trials < 1:
        raise ValueError(f"trials must be an integer >= 1, got {trials!r}")
    agents = list(agents)
    cells = [(k, name) for k in agents for name in policies]
    workers = worker_count(workers, work=sum(k for k, _ in cells) * trials)  # agent-episodes
    env_kwargs = {**policy_observation(policies, env_kwargs), **(env_kwargs or {}), "device": device}
    run = partial(_cell, task=task, trials=trials, seed=seed, env_kwargs=env_kwargs, make_policy=make_policy,
                  deterministic=deterministic, faults=faults, hold_steps=hold_steps, drift_limit=drift_limit)
    if workers > 1 and len(cells) > 1:
        _check_cells(cells, task=task, seed=seed, env_kwargs=env_kwargs, make_policy=make_policy, faults=faults,
                     hold_steps=hold_steps)
    with tqdm(total=len(cells), desc="evaluate", disable=not progress, unit="cell") as bar:
        def done(cell):
            bar.set_postfix_str(f"{cell[1]} K={cell[0]}")
            bar.update()

        return ordered_map(run, cells, workers=workers, threads=torch.get_num_threads(), cost=lambda c: c[0],
                           done=done)


def _check_cells(cells, *, task, seed, env_kwargs, make_policy, faults, hold_steps) -> None:
    """Raise here, before any worker starts, what every cell would raise there: a bad
    option, env parameter or policy name (the torch RNG is left as it was)."""
    if not isinstance(hold_steps, int) or hold_steps < 0:
        raise ValueError(f"hold_steps must be an integer >= 0, got {hold_steps!r}")
    with torch.random.fork_rng(devices=[]):
        env = make_env(task, num_agents=min(k for k, _ in cells), batch_size=[1], seed=seed, expert_labels=False,
                       **env_kwargs)
        for name in dict.fromkeys(name for _, name in cells):
            _policy(make_policy, name, env, faults, seed)


def _policy(make_policy, name: str, env, faults, seed: int):
    """The named policy for ``env``, its messages through the faults' channel when there are faults."""
    if faults is None:
        return make_policy(name, env)
    return make_policy(name, env, channel=faults.channel(seed=seed))


def _cell(cell: tuple[int, str], *, task, trials, seed, env_kwargs, make_policy, deterministic, faults, hold_steps,
          drift_limit) -> dict:
    """The row of one (K, policy) cell: its own env and policy, from the seeds alone."""
    k, name = cell
    env = make_env(task, num_agents=k, batch_size=[trials], seed=seed, expert_labels=False, **env_kwargs)
    limit = 0.5 * env.d_lim if drift_limit is None else drift_limit
    if faults is not None:
        env = faults.apply(env, seed=seed)
    policy = _policy(make_policy, name, env, faults, seed)
    if not deterministic:
        torch.manual_seed(seed)
    episodes = run_episodes(env, policy, deterministic=deterministic, hold_steps=hold_steps)
    hold = None
    if hold_steps:
        hold = hold_outcome(episodes.goal, episodes.centroids, episodes.times, hold_steps=hold_steps,
                            drift_limit=limit)
    return {"task": task, "policy": name, "num_agents": k, **summarize(episodes.times, hold),
            **summarize_wrappers(episodes)}


def write_results(rows: list[dict], out_dir: str | Path, *, plot: bool = True) -> dict[str, Path]:
    """``results.csv``, ``results.json`` and (with ``plot``) ``results.png`` in ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"csv": out / "results.csv", "json": out / "results.json"}
    with open(paths["csv"], "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=COLUMNS)
        writer.writeheader()
        writer.writerows({c: row.get(c, math.nan) for c in COLUMNS} for row in rows)
    paths["json"].write_text(json.dumps(rows, indent=2, allow_nan=True) + "\n")
    if plot:
        from swarm_rl.evaluation.plots import plot_results

        paths["png"] = plot_results(rows, out / "results.png")
    return paths


def format_table(rows: list[dict]) -> str:
    """A Markdown table of the rows (times in steps, convergence rate in percent); with
    the hold columns (hold and met rates in percent, centroid drift) where any row has them,
    and the wrappers' columns (shield %, guard %, lost start links) where any row ran one."""
    held = any(not math.isnan(r.get("hold_rate", math.nan)) for r in rows)
    wrapped = any(not math.isnan(r.get(c, math.nan)) for r in rows for c in WRAPPER_COLUMNS.values())
    head = "| task | policy | K | trials | CR % | mean t | std t | p95 t |"
    rule = "|---|---|---:|---:|---:|---:|---:|---:|"
    if held:
        head, rule = head + " hold % | met % | drift med | drift max |", rule + "---:|---:|---:|---:|"
    if wrapped:
        head, rule = head + " shield % | guard % | lost links |", rule + "---:|---:|---:|"
    lines = [head, rule]
    for r in rows:
        line = (
            f"| {r['task']} | {r['policy']} | {r['num_agents']} | {r['trials']} | "
            f"{r['convergence_rate']:.0f} | {r['mean_time']:.1f} | {r['std_time']:.1f} | {r['p95_time']:.0f} |"
        )
        if held:
            line += (f" {r['hold_rate']:.0f} | {r['met_rate']:.0f} | {r['median_drift']:.2f} |"
                     f" {r['max_drift']:.2f} |")
        if wrapped:
            shares = " | ".join("-" if math.isnan(r.get(c, math.nan)) else f"{r[c]:.1f}"
                                for c in WRAPPER_COLUMNS.values())
            line += f" {shares} | {r.get('lost_start_links', '-')} |"
        lines.append(line)
    return "\n".join(lines)
