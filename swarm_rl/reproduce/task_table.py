"""Any registered task's table: its expert, its baselines and the learned policies given,
at the task's default sizes (``swarm-rl reproduce --task NAME --policy LABEL=FILE``).

The section is named ``task_<NAME>`` (``DIR/task_<NAME>/``), so the report can hold one per
task; its claim is the question every new task asks: does each learned policy beat every
baseline (the laws without the expert's knowledge) at every K?
"""

from __future__ import annotations

import time
from pathlib import Path

from swarm_rl.reproduce.common import (
    BEATS_RULE,
    Settings,
    beats_all,
    cell,
    checkpoint_info,
    evaluate_labelled,
    markdown_table,
)
from swarm_rl.reproduce.figures import plot_with_intervals
from swarm_rl.tasks import get_task

PREFIX = "task_"
TITLE = "Task table"
FULL_TRIALS, QUICK_TRIALS = 50, 3


def section_name(task: str) -> str:
    return f"{PREFIX}{task}"


def run(out_dir: Path, settings: Settings) -> dict:
    t0 = time.perf_counter()
    task = get_task(settings.task)
    laws = list(task.policies)
    learned = {label: str(path) for label, path in settings.policies.items()}
    clash = sorted(set(learned) & set(laws))
    if clash:
        raise ValueError(f"--policy label {clash[0]!r} is one of the task's laws; choose another label")
    agents = task.agents[:2] if settings.quick else task.agents
    trials = {k: QUICK_TRIALS if settings.quick else FULL_TRIALS for k in agents}
    rows = evaluate_labelled(task=task.name, policies={**{law: law for law in laws}, **learned}, trials_per_k=trials,
                             seed=settings.seed, progress=settings.progress, workers=settings.workers)
    policies = [*laws, *learned]
    folder = Path(out_dir) / section_name(task.name)
    figure = plot_with_intervals(rows, folder / "performance.png", policies=policies, time_name=task.time_name,
                                 title=f"{task.name}, seed {settings.seed}")
    return {"title": f"Task {task.name}", "task": task.name, "rows": rows, "policies": policies,
            "baselines": laws[1:], "learned": list(learned), "time_name": task.time_name, "seed": settings.seed,
            "trials_per_k": trials, "figures": [str(figure.relative_to(out_dir))],
            "checkpoints": [checkpoint_info(path) for path in learned.values()], "wall_s": time.perf_counter() - t0}


def markdown(data: dict) -> str:
    return (f"`{data['task']}`: the expert (`centralized`), the baselines and the learned policies, evaluation "
            f"seed {data['seed']}, paired initial states per K, most likely action. Cells: CR [95% Wilson] / "
            f"mean {data['time_name']} [95% t-interval].\n\n" + markdown_table(data["rows"], data["policies"])
            + "\n\n" + "\n\n".join(f"![{Path(f).stem}]({f})" for f in data["figures"]) + "\n")


def claims(data: dict) -> list[dict]:
    rows, ks = data["rows"], sorted({r["num_agents"] for r in data["rows"]})
    out = []
    if not data["baselines"]:  # nothing to beat: no claim
        return out
    for label in data["learned"]:
        won, verdict = beats_all(rows, label, data["baselines"])
        cr = ", ".join(f"{cell(rows, label, k)['convergence_rate']:.0f}" for k in ks)
        out.append({
            "claim": f"{data['task']}: {label} beats every baseline ({', '.join(data['baselines'])}) at every K.",
            "verdict": verdict,
            "evidence": f"{label} CR % at K = {ks}: {cr}; beats " + "; ".join(f"{b} at K = {v}" for b, v in won.items())
                        + BEATS_RULE,
            "figure": data["figures"][0]})
    return out
