"""What every reproduce section shares: settings, labelled evaluation, section files."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from swarm_rl.evaluation import evaluate
from swarm_rl.evaluation.policies import resolve_policy
from swarm_rl.reproduce.stats import with_intervals

ROOT = Path(__file__).resolve().parents[2]
CHECKPOINTS = ROOT / "checkpoints"
QUICK_HORIZON = 100  # quick runs stop trials that do not converge early: they check the pipeline


@dataclass
class Settings:
    """Options shared by the sections (set once by ``swarm-rl reproduce``).

    Attributes:
        quick: tiny sizes (smoke test); numbers are then not meaningful.
        progress: show progress bars.
        seed: seed of every evaluation's initial states (never used in training).
        sweep_dir: where the communication-size sweep's policies are looked for (and
            missing ones written; in quick mode they go under the section's folder).
        jobs: processes that train the sweep's missing policies at once.
        checkpoints: label -> shipped policy file.
        command: the command line that produced the run (recorded in the section files).
        workers: processes each evaluation runs its cells on (results identical to 1;
            ``"auto"``: every core, one for a small evaluation).
        task: a registered task for the generic task section (:mod:`~swarm_rl.reproduce.task_table`).
        policies: label -> policy file of that section's learned policies.
    """

    quick: bool = False
    progress: bool = True
    seed: int = 1000
    sweep_dir: Path = CHECKPOINTS / "sweep"
    jobs: int = 1
    checkpoints: dict = field(default_factory=lambda: {
        "learned_n25": CHECKPOINTS / "rendezvous_n25.pt",
        "learned_n0": CHECKPOINTS / "rendezvous_n0.pt",
        "learned_pa_n25": CHECKPOINTS / "particle_assignment_n25.pt",
        "learned_pa_n25_k20": CHECKPOINTS / "particle_assignment_n25_k20.pt",
        **{f"learned_gn_n{n}": CHECKPOINTS / f"guided_navigation_n{n}.pt" for n in (0, 2, 25)},
    })
    command: str = ""
    workers: int | str = 1
    task: str | None = None
    policies: dict = field(default_factory=dict)


@dataclass(frozen=True)
class LabelledPolicies:
    """``evaluate``'s ``make_policy`` for rows named by label (``learned_n25``) rather
    than by a checkpoint's path (an object, so that it pickles for ``evaluate``'s workers)."""

    policies: dict

    def __call__(self, label, env):
        return resolve_policy(str(self.policies[label]), env)

    def observation(self, *labels, env_kwargs: dict | None = None) -> dict:
        """The env options (``{"observe": [...]}`` or ``{}``) the files of ``labels`` (default:
        all) read; a ValueError where they, or ``env_kwargs``, disagree."""
        from swarm_rl.evaluation.policies import policy_observation

        return policy_observation([str(self.policies[label]) for label in labels or self.policies], env_kwargs)


def evaluate_labelled(*, task: str, policies: dict[str, str | Path], trials_per_k: dict[int, int],
                      seed: int, progress: bool, deterministic: bool = True, hold_steps: int = 0,
                      workers: int | str = 1, env_kwargs: dict | None = None) -> list[dict]:
    """``evaluate`` at each K with its own trial count (every policy on the same initial
    states of that K), each row with its 95% intervals (:func:`with_intervals`);
    ``hold_steps``: the hold window after the goal, ``workers``: processes, ``env_kwargs``:
    env options (``evaluate``'s), to which the observation blocks the policy files read are
    added. Policy files that read different blocks are evaluated in separate runs, one per
    set of blocks (laws with the files that read none): the blocks draw nothing from the
    env's generator, so every run starts from the same states."""
    labelled = LabelledPolicies(policies)
    groups: dict[tuple, list] = {}
    for label in policies:
        observe = labelled.observation(label, env_kwargs=env_kwargs).get("observe", [])
        groups.setdefault(tuple(observe), []).append(label)
    rows = []
    for observe, labels in groups.items():
        kwargs = {**(env_kwargs or {}), **({"observe": list(observe)} if observe else {})}
        for trials in dict.fromkeys(trials_per_k.values()):  # one evaluate (one worker pool) per trial count
            agents = [k for k, n in trials_per_k.items() if n == trials]
            rows += evaluate(task=task, policies=labels, agents=agents, trials=trials, seed=seed,
                             make_policy=labelled, deterministic=deterministic,
                             hold_steps=hold_steps, workers=workers, progress=progress, env_kwargs=kwargs)
    sizes, names = list(trials_per_k), list(policies)
    rows.sort(key=lambda r: (sizes.index(r["num_agents"]), names.index(r["policy"])))
    return [with_intervals(r) for r in rows]


def checkpoint_info(path: str | Path) -> dict:
    """Path, training iterations and stored config of a policy file (for the report)."""
    from swarm_rl.io.checkpoint import load

    payload = load(path)
    return {"path": relative_path(path), "task": payload["task"], "net": payload["net"],
            "iteration": payload.get("iteration"), "config": payload.get("config"),
            "versions": payload.get("versions")}


def relative_path(path: str | Path) -> str:
    path = Path(path).resolve()
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def write_section(out_dir: Path, name: str, data: dict) -> Path:
    """``DIR/<name>/<name>.json``: the section's tables, figures and settings."""
    folder = Path(out_dir) / name
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.json"
    path.write_text(json.dumps({"section": name, **data}, indent=1, default=str, allow_nan=True) + "\n")
    return path


def read_section(out_dir: Path, name: str) -> dict | None:
    path = Path(out_dir) / name / f"{name}.json"
    return json.loads(path.read_text()) if path.is_file() else None


def cell(rows: list[dict], policy: str, k: int) -> dict:
    """The row of one (policy, K)."""
    for r in rows:
        if r["policy"] == policy and r["num_agents"] == k:
            return r
    raise KeyError(f"no row for policy {policy!r} at K = {k}")


def beats(rows: list[dict], a: str, b: str, k: int) -> bool:
    """``a`` beats ``b`` at ``K``: a higher CR, or the same CR and a shorter mean time."""
    ra, rb = cell(rows, a, k), cell(rows, b, k)
    if ra["convergence_rate"] != rb["convergence_rate"]:
        return ra["convergence_rate"] > rb["convergence_rate"]
    return ra["convergence_rate"] > 0 and ra["mean_time"] < rb["mean_time"]


def beats_all(rows: list[dict], policy: str, rivals: list[str]) -> tuple[dict, str]:
    """``({rival: [K where policy beats it]}, verdict)``: "holds" when it beats every rival at
    every K of ``rows``, "partly" when at some, else "does not hold" (:func:`beats`)."""
    ks = sorted({r["num_agents"] for r in rows})
    won = {b: [k for k in ks if beats(rows, policy, b, k)] for b in rivals}
    verdict = ("holds" if all(len(v) == len(ks) for v in won.values())
               else "partly" if any(won.values()) else "does not hold")
    return won, verdict


BEATS_RULE = " (a higher CR, or the same CR and a shorter mean time)"


def fmt_cell(r: dict) -> str:
    """``100% [93, 100] / 9.4 [9.0, 9.8]``: CR with its Wilson interval, time with its t-interval."""
    cr = f"{r['convergence_rate']:.0f}% [{r['cr_lo']:.0f}, {r['cr_hi']:.0f}]"
    if math.isnan(r["mean_time"]):
        return f"{cr} / -"
    if math.isnan(r["time_lo"]):
        return f"{cr} / {r['mean_time']:.1f}"
    return f"{cr} / {r['mean_time']:.1f} [{r['time_lo']:.1f}, {r['time_hi']:.1f}]"


def hold_table(rows: list[dict], policies: list[str]) -> str:
    """K down, policies across: hold rate % / largest centroid drift of the converged trials."""
    ks = sorted({r["num_agents"] for r in rows})
    lines = ["| K | " + " | ".join(policies) + " |", "|---:|" + "---|" * len(policies)]
    for k in ks:
        cells = [cell(rows, p, k) for p in policies]
        lines.append(f"| {k} | " + " | ".join(
            "-" if math.isnan(c["hold_rate"]) else f"{c['hold_rate']:.0f}% / {c['max_drift']:.2f}" for c in cells) + " |")
    return "\n".join(lines)


def markdown_table(rows: list[dict], policies: list[str]) -> str:
    """K down, policies across, cells from :func:`fmt_cell`."""
    ks = sorted({r["num_agents"] for r in rows})
    lines = ["| K | trials | " + " | ".join(policies) + " |", "|---:|---:|" + "---|" * len(policies)]
    for k in ks:
        trials = cell(rows, policies[0], k)["trials"]
        lines.append(f"| {k} | {trials} | " + " | ".join(fmt_cell(cell(rows, p, k)) for p in policies) + " |")
    return "\n".join(lines)
