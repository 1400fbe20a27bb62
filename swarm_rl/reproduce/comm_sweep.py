"""Communication-size sweep (paper Fig. res3): rendezvous policies trained with message size
n in {0, 1, 2, 3, 5, 10, 25} and several training seeds (``configs/sweep_rendezvous.yaml``:
the paper's summed inflow, a reduced budget), evaluated on paired initial states; tests the
paper's sudden drop from n = 2 to n = 1."""

from __future__ import annotations

import statistics
import time
from pathlib import Path

import matplotlib.pyplot as plt

from swarm_rl.reproduce.common import Settings, cell, checkpoint_info, evaluate_labelled
from swarm_rl.reproduce.figures import save
from swarm_rl.reproduce.training import member_path, train_members

NAME = "comm_sweep"
TITLE = "Communication-size sweep"
SIZES = (0, 1, 2, 3, 5, 10, 25)
FULL = {"seeds": (0, 1, 2), "trials": {10: 20, 20: 20, 50: 20, 100: 20}, "iterations": None}
QUICK = {"seeds": (0,), "trials": {10: 3}, "iterations": 3}


def label(n: int, seed: int) -> str:
    return f"n{n}_seed{seed}"


def members(out_dir: Path, settings: Settings, size: dict, sizes=SIZES) -> dict[str, Path]:
    """label -> policy file of every (n, seed) of the sweep, the missing ones trained as one
    sweep (``training.train_members``: run folders under the section's ``runs/``; quick
    mode: ``size["iterations"]`` batches, run folders in ``quick_runs/``, the files under
    the section's folder, never in ``checkpoints/sweep``)."""
    paths, missing = {}, {}
    for seed in size["seeds"]:
        for n in sizes:
            path = member_path(n, seed, settings.sweep_dir)
            if not path.is_file() and settings.quick:
                path = member_path(n, seed, Path(out_dir) / NAME / "checkpoints")
            if not path.is_file():
                missing[n, seed] = path
            paths[label(n, seed)] = path
    if missing:
        runs = Path(out_dir) / NAME / ("quick_runs" if settings.quick else "runs")  # a folder per config
        train_members(missing, runs_dir=runs, iterations=size["iterations"],
                      jobs=settings.jobs, log=print if settings.progress else lambda *_: None)
    return paths


def summary(rows: list[dict], seeds, ks) -> list[dict]:
    """Per (n, K): CR and t_RV over the seeds (mean, min, max), and each seed's values."""
    out = []
    for n in SIZES:
        for k in ks:
            cells = [cell(rows, label(n, s), k) for s in seeds]
            crs = [c["convergence_rate"] for c in cells]
            ts = [c["mean_time"] for c in cells if c["successes"]]
            out.append({"n": n, "num_agents": k, "cr_mean": statistics.fmean(crs), "cr_min": min(crs),
                        "cr_max": max(crs), "cr_seeds": crs,
                        "time_mean": statistics.fmean(ts) if ts else float("nan"), "time_seeds": ts})
    return out


def scores(table: list[dict], seeds) -> dict[int, list[float]]:
    """n -> each seed's convergence rate averaged over K (the sweep's performance score)."""
    return {n: [statistics.fmean(r["cr_seeds"][i] for r in table if r["n"] == n) for i in range(len(seeds))]
            for n in SIZES}


def run(out_dir: Path, settings: Settings) -> dict:
    t0 = time.perf_counter()
    size = QUICK if settings.quick else FULL
    paths = members(out_dir, settings, size)
    t1 = time.perf_counter()
    rows = evaluate_labelled(task="rendezvous", policies=paths, trials_per_k=size["trials"],
                             seed=settings.seed, progress=settings.progress, workers=settings.workers)
    ks = list(size["trials"])
    table = summary(rows, size["seeds"], ks)
    figure = _plot(table, scores(table, size["seeds"]), Path(out_dir) / NAME / "comm_sweep.png", ks)
    return {
        "title": TITLE, "sizes": list(SIZES), "seeds": list(size["seeds"]), "trials_per_k": size["trials"],
        "seed": settings.seed, "rows": rows, "table": table, "figures": [str(figure.relative_to(out_dir))],
        "checkpoints": [checkpoint_info(p) for p in paths.values()],
        "train_s": t1 - t0, "wall_s": time.perf_counter() - t0,
    }


def _plot(table: list[dict], score: dict, path: Path, ks: list[int]) -> Path:
    fig, axes = plt.subplots(1, 3, figsize=(14, 4), constrained_layout=True)
    x = {n: i for i, n in enumerate(SIZES)}
    for k in ks:
        rows = [r for r in table if r["num_agents"] == k]
        line = axes[0].plot([x[r["n"]] for r in rows], [r["cr_mean"] for r in rows], marker="o", label=f"K={k}")
        for r in rows:
            axes[0].scatter([x[r["n"]]] * len(r["cr_seeds"]), r["cr_seeds"], s=10, color=line[0].get_color(), alpha=0.5)
            axes[1].scatter([x[r["n"]]] * len(r["time_seeds"]), r["time_seeds"], s=10, color=line[0].get_color(), alpha=0.5)
        axes[1].plot([x[r["n"]] for r in rows], [r["time_mean"] for r in rows], marker="o", label=f"K={k}")
    axes[2].boxplot([score[n] for n in SIZES], positions=list(range(len(SIZES))))
    axes[0].set(ylabel="convergence rate [%] (dots: seeds)", ylim=(-5, 105), title="convergence rate")
    axes[1].set(ylabel="t_RV [steps] (successful trials)", yscale="log", title="completion time")
    axes[2].set(ylabel="CR averaged over K [%]", ylim=(-5, 105), title="score per training seed")
    for ax in axes:
        ax.set_xticks(range(len(SIZES)), [str(n) for n in SIZES])
        ax.set_xlabel("message size n")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    return save(fig, path)


def markdown(data: dict) -> str:
    ks = sorted({r["num_agents"] for r in data["table"]})
    lines = ["| n | " + " | ".join(f"K={k} CR mean [min, max]" for k in ks) + " | " +
             " | ".join(f"K={k} t_RV" for k in ks) + " |", "|---:|" + "---|" * (2 * len(ks))]
    for n in data["sizes"]:
        rows = [next(r for r in data["table"] if r["n"] == n and r["num_agents"] == k) for k in ks]
        lines.append(f"| {n} | " + " | ".join(f"{r['cr_mean']:.0f}% [{r['cr_min']:.0f}, {r['cr_max']:.0f}]" for r in rows)
                     + " | " + " | ".join(f"{r['time_mean']:.1f}" for r in rows) + " |")
    return (
        f"Training seeds {data['seeds']} per n, evaluation seed {data['seed']}, trials per K "
        f"{data['trials_per_k']} (paired across all policies); t_RV is the mean over seeds of each "
        f"seed's mean over its successful trials. Training took {data['train_s']:.0f} s in this run "
        "(0 when every policy file was already there).\n\n" + "\n".join(lines)
        + f"\n\n![comm sweep]({data['figures'][0]})\n"
    )


def claims(data: dict) -> list[dict]:
    score = scores(data["table"], data["seeds"])
    mean = {n: statistics.fmean(v) for n, v in score.items()}
    drops = {(a, b): mean[b] - mean[a] for a, b in zip(SIZES[:-1], SIZES[1:])}  # going down from b to a
    drop21 = drops[(1, 2)]
    spread = max(statistics.pstdev(score[1]), statistics.pstdev(score[2]))
    largest = max(drops, key=drops.get)
    verdict = ("holds" if largest == (1, 2) and drop21 > 2 * spread else
               "partly" if drop21 > 0 else "does not hold")
    text = ", ".join(f"n={n}: {mean[n]:.0f}" for n in SIZES)
    return [{
        "claim": "Performance falls as n shrinks, with a sudden drop from n = 2 to n = 1.",
        "verdict": verdict,
        "evidence": f"CR averaged over K and seeds: {text}; drop n=2 -> 1: {drop21:.0f} points (seed spread "
                    f"{spread:.0f}); largest adjacent drop: n={largest[1]} -> {largest[0]} "
                    f"({drops[largest]:.0f}); holds: the 2 -> 1 drop is the largest and > 2x the seed spread",
        "figure": data["figures"][0],
    }, {
        "claim": "The n = 2 policy achieves performance comparable to the full message size (n = 25).",
        "verdict": "holds" if mean[2] >= mean[25] - 10 else "partly" if mean[2] >= mean[25] - 25 else "does not hold",
        "evidence": f"CR averaged over K and seeds: n=2 {mean[2]:.0f}, n=25 {mean[25]:.0f}; holds: within 10 points, "
                    "partly: within 25",
        "figure": data["figures"][0],
    }]
