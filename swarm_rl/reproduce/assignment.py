"""Particle assignment (paper Figs. PA_example and pa_performance): trajectories of 2 and 15
agents under the expert and the learned policy, and t_PA / convergence rate against K for
the expert and the learned policy (most likely action, and sampled as the paper's agents do)."""

from __future__ import annotations

import time
from pathlib import Path

import matplotlib.pyplot as plt
import torch
from matplotlib.collections import EllipseCollection

from swarm_rl import keys
from swarm_rl.tasks import make_env
from swarm_rl.evaluation import run_episodes
from swarm_rl.evaluation.render import draw_frame
from swarm_rl.reproduce.common import LabelledPolicies, Settings, cell, checkpoint_info, evaluate_labelled, markdown_table
from swarm_rl.reproduce.figures import plot_with_intervals, save

NAME = "assignment"
TITLE = "Particle assignment"
POLICIES = ["centralized", "learned_pa_n25", "learned_pa_n25_sampled"]
FULL_TRIALS = {2: 100, 5: 100, 10: 100, 15: 100, 20: 100, 50: 25}
QUICK_TRIALS = {2: 3, 5: 3}
EXAMPLES = (2, 15)


def trajectories(settings: Settings, policies: dict) -> tuple[dict, dict]:
    """(K, policy) -> recorded frames of trial 0, and -> its t_PA (NaN: not reached)."""
    frames, times = {}, {}
    factory = LabelledPolicies(policies)
    for k in EXAMPLES:
        for name, sampled in (("centralized", False), ("learned_pa_n25", True)):
            env = make_env("particle_assignment", num_agents=k, batch_size=[1], seed=settings.seed, expert_labels=False,
                           **factory.observation(name))
            torch.manual_seed(settings.seed)
            episodes = run_episodes(env, factory(name, env), record=True, deterministic=not sampled,
                                    max_steps=40 if settings.quick else None)
            frames[(k, name)], times[(k, name)] = episodes.frames, episodes.times[0].item()
    return frames, times


def _plot_trajectories(frames: dict, times: dict, path: Path, env_eps: float) -> Path:
    fig, axes = plt.subplots(len(EXAMPLES), 2, figsize=(9, 4.5 * len(EXAMPLES)), constrained_layout=True, squeeze=False)
    for (k, name), ax in zip(frames, axes.flat):
        episode = frames[(k, name)]
        env = make_env("particle_assignment", num_agents=k, batch_size=[1], seed=0, expert_labels=False)
        track = torch.stack([f[keys.POSITIONS][0] for f in episode])  # [T, K, 2]
        draw_frame(ax, episode[-1], env=env, step=len(episode) - 1)
        for i in range(k):
            ax.plot(track[:, i, 0], track[:, i, 1], lw=0.8, color="tab:gray")
        ax.scatter(track[0, :, 0], track[0, :, 1], s=10, marker="x", color="black", label="start")
        ax.add_collection(EllipseCollection(2 * env_eps, 2 * env_eps, 0.0, units="xy", offsets=track[-1].numpy(),
                                            offset_transform=ax.transData, facecolors="none",
                                            edgecolors="tab:orange", linewidths=0.8))
        t = times[(k, name)]
        outcome = f"t_PA = {t:.0f}" if t == t else "not completed"
        ax.set_title(f"K = {k}, {name}{' (sampled)' if name != 'centralized' else ''}: {outcome}", fontsize=9)
        pts = torch.cat([track.flatten(0, 1), episode[0][keys.TARGETS][0]])
        lo, hi = pts.min(0).values - env_eps - 0.1, pts.max(0).values + env_eps + 0.1
        ax.set_xlim(lo[0].item(), hi[0].item())
        ax.set_ylim(lo[1].item(), hi[1].item())
    axes.flat[0].legend(fontsize=7, loc="best")
    return save(fig, path, dpi=90)


def run(out_dir: Path, settings: Settings) -> dict:
    t0 = time.perf_counter()
    trials = QUICK_TRIALS if settings.quick else FULL_TRIALS
    path = settings.checkpoints["learned_pa_n25"]
    rows = evaluate_labelled(task="particle_assignment", policies={"centralized": "centralized", "learned_pa_n25": path},
                             trials_per_k=trials, seed=settings.seed, progress=settings.progress,
                             workers=settings.workers)
    sampled = evaluate_labelled(task="particle_assignment", policies={"learned_pa_n25_sampled": path},
                                trials_per_k=trials, seed=settings.seed, progress=settings.progress, deterministic=False,
                                workers=settings.workers)
    rows += sampled
    folder = Path(out_dir) / NAME
    perf = plot_with_intervals(rows, folder / "performance.png", policies=POLICIES, time_name="t_PA",
                               title=f"particle assignment, seed {settings.seed}")
    frames, times = trajectories(settings, {"centralized": "centralized", "learned_pa_n25": path})
    env = make_env("particle_assignment", num_agents=2, batch_size=[1], seed=0, expert_labels=False)
    examples = _plot_trajectories(frames, times, folder / "trajectories.png", env.eps)
    return {
        "title": TITLE, "rows": rows, "policies": POLICIES, "seed": settings.seed, "trials_per_k": trials,
        "examples": {f"K{k}_{name}": t for (k, name), t in times.items()},
        "figures": [str(examples.relative_to(out_dir)), str(perf.relative_to(out_dir))],
        "checkpoints": [checkpoint_info(path)], "wall_s": time.perf_counter() - t0,
    }


def markdown(data: dict) -> str:
    examples = ", ".join(f"{k}: {'t_PA = %.0f' % t if t == t else 'not completed'}" for k, t in data["examples"].items())
    return (
        f"Evaluation seed {data['seed']}, paired initial states per K; `_sampled` draws each action from the "
        "policy's distribution (the paper's agents do), the other learned column takes the most likely action. "
        "Cells: CR [95% Wilson] / mean t_PA [95% t-interval] in steps.\n\n"
        + markdown_table(data["rows"], data["policies"])
        + f"\n\nExamples (trial 0 of seed {data['seed']}; learned actions sampled): {examples}.\n\n"
        + "\n\n".join(f"![{Path(f).stem}]({f})" for f in data["figures"]) + "\n"
    )


def claims(data: dict) -> list[dict]:
    rows, fig = data["rows"], data["figures"][1]
    ks = sorted({r["num_agents"] for r in rows})
    small = [k for k in ks if k <= 5]

    def ratio(policy, k):
        return cell(rows, policy, k)["mean_time"] / cell(rows, "centralized", k)["mean_time"]

    def comparable(policy, k):
        return cell(rows, policy, k)["convergence_rate"] >= 90 and ratio(policy, k) <= 1.25

    ok = [k for k in small if comparable("learned_pa_n25_sampled", k)]
    ok_det = [k for k in small if comparable("learned_pa_n25", k)]
    big = max(k for k in ks if k <= 20)
    cr = {p: [cell(rows, p, k)["convergence_rate"] for k in ks] for p in POLICIES[1:]}
    drop = min(cr["learned_pa_n25"][0] - cr["learned_pa_n25"][ks.index(big)],
               cr["learned_pa_n25_sampled"][0] - cr["learned_pa_n25_sampled"][ks.index(big)])
    done = [k for k, t in data["examples"].items() if k.endswith("learned_pa_n25") and t == t]
    return [
        {"claim": "Particle assignment: the learned policy is comparable with the centralized policy for few agents.",
         "verdict": "holds" if len(ok) == len(small) else "partly" if ok or ok_det else "does not hold",
         "evidence": "time ratio learned/expert (sampled; most likely action) at K = "
                     + ", ".join(f"{k}: {ratio('learned_pa_n25_sampled', k):.2f}; {ratio('learned_pa_n25', k):.2f}" for k in small)
                     + f"; comparable (CR >= 90% and ratio <= 1.25) at K = {ok} sampled, {ok_det} most likely", "figure": fig},
        {"claim": "Particle assignment: the learned policy suffers from convergence issues for larger swarms.",
         "verdict": "holds" if drop >= 10 else "partly" if drop > 0 or cr["learned_pa_n25"][-1] < 90 else "does not hold",
         "evidence": "learned CR (most likely; sampled) at K = " + ", ".join(
             f"{k}: {a:.0f}%; {b:.0f}%" for k, a, b in zip(ks, cr["learned_pa_n25"], cr["learned_pa_n25_sampled"]))
         + f"; holds: CR falls by >= 10 points from K = {ks[0]} to K = {big} in both", "figure": fig},
        {"claim": "Particle assignment examples (2 and 15 agents): the learned policy completes them "
                  "(following, exploring and conflict resolution are read from the figure, not measured).",
         "verdict": "holds" if len(done) == len(EXAMPLES) else "partly" if done else "does not hold",
         "evidence": f"learned examples completed: {done or 'none'} of K = {list(EXAMPLES)}", "figure": data["figures"][0]},
    ]
