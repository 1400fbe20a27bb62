"""Sample efficiency: imitation (DAgger) against PPO from scratch on rendezvous, K = 10.

Both methods get the same budget of environment steps (batches of ``num_envs x 48``
swarm steps) and the same architecture; the learned policy is evaluated every
``--interval`` batches on the held-out evaluation seed (25 trials, most likely action).
Imitation additionally queries the centralized expert at every step (that is its
supervision; it costs no environment steps). PPO starts from a random network, with the
finetune config's reward (-1 per step plus the diameter decrease) and ``--ppo`` overrides.

Writes ``results.csv`` (one row per method, seed and evaluation point), ``summary.md``
(environment steps to reach ``--target-cr`` % convergence with mean t_RV within
``--target-ratio`` x the expert's) and ``sample_efficiency.png``.

    python benchmarks/sample_efficiency.py --iterations 300 --interval 50 --seeds 0 1 2
    python benchmarks/sample_efficiency.py --replot results.csv dense/results.csv  # merge, redraw
"""

from __future__ import annotations

import argparse
import csv
import math
import time
from pathlib import Path

import torch

PPO_DEFAULTS = ["train.lr=1e-3", "ppo.clip_epsilon=0.2", "ppo.entropy_coef=0.01", "ppo.critic_warmup=0"]


def _run(method: str, seed: int, args) -> list[dict]:
    from swarm_rl.trainers import dagger, finetune_ppo
    from swarm_rl.trainers.config import load_config

    common = [f"seed={seed}", f"train.iterations={args.iterations}", f"eval.interval={args.interval}",
              "eval.agents=[10]", f"eval.trials={args.trials}", "eval.final_agents=[10]",
              f"eval.final_trials={args.trials}", "eval.baselines=[]", f"eval.seed={args.eval_seed}",
              f"logger.out_dir={args.runs / f'{method}_seed{seed}'}"]
    if method == "imitation":
        cfg, trainer = load_config(common), dagger
    else:
        cfg, trainer = load_config(["stage=finetune", "init=none", *PPO_DEFAULTS, *args.ppo, *common]), finetune_ppo
    frames = cfg.env.num_envs * cfg.collector.steps_per_batch
    start = time.perf_counter()
    history = trainer.train(cfg, progress=False)["history"]
    wall = time.perf_counter() - start
    rows = []
    for i, metrics in enumerate(history, start=1):
        if "eval/convergence_rate_K10" in metrics:
            rows.append({"method": method, "seed": seed, "batches": i, "env_steps": i * frames,
                         "convergence_rate": metrics["eval/convergence_rate_K10"],
                         "mean_time": metrics["eval/mean_time_K10"], "wall_s": round(wall, 1)})
    return rows


def _reached(rows: list[dict], expert_time: float, args) -> float:
    """First env-step count at which the criterion holds (NaN: never)."""
    for r in sorted(rows, key=lambda r: r["env_steps"]):
        if r["convergence_rate"] >= args.target_cr and r["mean_time"] <= args.target_ratio * expert_time:
            return r["env_steps"]
    return math.nan


def _plot(rows: list[dict], expert_time: float, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_cr, ax_t) = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    for method, colour in (("imitation", "tab:blue"), ("ppo", "tab:red")):
        for seed in sorted({r["seed"] for r in rows if r["method"] == method}):
            cell = sorted((r for r in rows if r["method"] == method and r["seed"] == seed),
                          key=lambda r: r["env_steps"])
            label = f"{method}" if seed == min(r["seed"] for r in rows if r["method"] == method) else None
            steps = [r["env_steps"] for r in cell]
            ax_cr.plot(steps, [r["convergence_rate"] for r in cell], marker="o", color=colour, alpha=0.7, label=label)
            ax_t.plot(steps, [r["mean_time"] for r in cell], marker="o", color=colour, alpha=0.7, label=label)
    ax_t.axhline(expert_time, color="k", ls="--", label="expert (SEC)")
    ax_t.axhline(1.5 * expert_time, color="k", ls=":", label="1.5 x expert")
    ax_cr.set(xlabel="environment steps (swarm steps)", ylabel="convergence rate [%]", ylim=(-5, 105),
              title="rendezvous K = 10, convergence rate")
    ax_t.set(xlabel="environment steps (swarm steps)", ylabel="mean t_RV [steps] (successful trials)",
             title="rendezvous K = 10, t_RV")
    for ax in (ax_cr, ax_t):
        ax.set_xscale("log")
        ax.grid(alpha=0.3)
        ax.legend()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _summary(rows: list[dict], expert_time: float, args) -> str:
    lines = [f"Expert (SEC) mean t_RV at K = 10: {expert_time:.2f} steps; criterion: convergence rate >= "
             f"{args.target_cr:.0f}% and mean t_RV <= {args.target_ratio} x expert = "
             f"{args.target_ratio * expert_time:.2f}.", "",
             "| method | seed | env steps to the criterion | final CR % | final mean t_RV | wall s |",
             "|---|---:|---:|---:|---:|---:|"]
    for method in ("imitation", "ppo"):
        for seed in args.seeds:
            cell = sorted((r for r in rows if r["method"] == method and r["seed"] == seed),
                          key=lambda r: r["env_steps"])
            if not cell:
                continue
            hit = _reached(cell, expert_time, args)
            budget = max(r["env_steps"] for r in cell)
            reached = f"{hit:.0f}" if hit == hit else f"never (within {budget})"
            last = cell[-1]
            lines.append(f"| {method} | {seed} | {reached} | {last['convergence_rate']:.0f} | "
                         f"{last['mean_time']:.1f} | {last['wall_s']} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--iterations", type=int, default=400, help="collector batches per run (the budget)")
    parser.add_argument("--interval", type=int, default=50, help="batches between evaluations")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--methods", nargs="+", default=["imitation", "ppo"], choices=["imitation", "ppo"])
    parser.add_argument("--trials", type=int, default=25)
    parser.add_argument("--eval-seed", type=int, default=1000)
    parser.add_argument("--target-cr", type=float, default=90.0)
    parser.add_argument("--target-ratio", type=float, default=1.5)
    parser.add_argument("--ppo", nargs="*", default=[], help="further PPO config overrides")
    parser.add_argument("--runs", type=Path, default=Path("runs/sample_efficiency"))
    parser.add_argument("--out", type=Path, default=Path("docs/results/sample_efficiency"))
    parser.add_argument("--replot", type=Path, nargs="+", metavar="CSV",
                        help="train nothing: merge these results.csv files into --out's summary and figure")
    args = parser.parse_args()
    torch.set_num_threads(1)

    from swarm_rl.evaluation import evaluate

    expert = evaluate(task="rendezvous", policies=["centralized"], agents=[10], trials=args.trials,
                      seed=args.eval_seed, progress=False)[0]["mean_time"]
    args.out.mkdir(parents=True, exist_ok=True)
    if args.replot:
        merged = {}  # a point measured in two files (same run, same batch) is kept once
        for path in args.replot:
            for r in csv.DictReader(open(path)):
                r = {k: (v if k == "method" else float(v)) for k, v in r.items()}
                r["seed"] = int(r["seed"])
                merged.setdefault((r["method"], r["seed"], r["env_steps"]), r)
        rows = list(merged.values())
        args.seeds = sorted({r["seed"] for r in rows})
        (args.out / "summary.md").write_text(_summary(rows, expert, args))
        _plot(rows, expert, args.out / "sample_efficiency.png")
        print(_summary(rows, expert, args))
        return
    rows: list[dict] = []
    for seed in args.seeds:
        for method in args.methods:
            rows += _run(method, seed, args)
            with open(args.out / "results.csv", "w", newline="") as f:  # rewritten after every run
                writer = csv.DictWriter(f, fieldnames=list(rows[0]))
                writer.writeheader()
                writer.writerows(rows)
            (args.out / "summary.md").write_text(_summary(rows, expert, args))
            _plot(rows, expert, args.out / "sample_efficiency.png")
            print(f"{method} seed {seed} done", flush=True)
    print(_summary(rows, expert, args))


if __name__ == "__main__":
    main()
