"""Guided navigation (beyond the paper): a task the swarm cannot solve without messages.

CR and t_GN against K for the expert, the local law (no messages) and the learned policies
with n = 0, 2 and 25, all trained on K = 10 with 2 informed agents; and the intent-vector
reading of the paper, asked of the n = 2 policy: does the inflow that an uninformed agent
receives point to the goal, up to one rotation or reflection of the plane?
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import matplotlib.pyplot as plt
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

from swarm_rl import keys
from swarm_rl.evaluation.policies import policy_observation, resolve_policy
from swarm_rl.reproduce.common import (
    BEATS_RULE,
    QUICK_HORIZON,
    Settings,
    beats_all,
    cell,
    checkpoint_info,
    evaluate_labelled,
    markdown_table,
)
from swarm_rl.reproduce.figures import plot_with_intervals, save
from swarm_rl.tasks import get_task, make_env

NAME = "guided_navigation"
TITLE = "Guided navigation: only 2 agents know the goal"
TASK = "guided_navigation"
LEARNED = {"learned_gn_n0": 0, "learned_gn_n2": 2, "learned_gn_n25": 25}
BASELINES = ["local", "flocking"]
POLICIES = ["centralized", *BASELINES, *LEARNED]
FULL_TRIALS = {10: 50, 20: 50, 50: 50, 100: 50}
QUICK_TRIALS = {10: 2, 20: 2}
INTENT_K, INTENT_SWARMS, INTENT_STEPS, PERMUTATIONS = 50, 16, 60, 1000
SECTOR = math.pi / 4  # "points to the goal": within 45 degrees, chance 1/4


@torch.no_grad()
def inflow_samples(path: Path, *, num_agents: int, swarms: int, steps: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The summed inflow ``c`` [N, n] of every uninformed, not yet arrived agent at every step
    of ``swarms`` episodes of the policy in ``path``, and the goal's direction from it [N]."""
    env = make_env(TASK, num_agents=num_agents, batch_size=[swarms], seed=seed, expert_labels=False,
                   **policy_observation([str(path)]))
    policy = resolve_policy(str(path), env)
    inflows, angles = [], []
    td = env.reset()
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for _ in range(steps):
            td = policy(td)
            inflow = td.get(keys.MESSAGE, None)  # what the agents received for this step (None at the start)
            if inflow is not None:
                offset = td.get(keys.GOAL).unsqueeze(-2) - td.get(keys.POSITIONS)  # [B, K, 2]
                keep = ~td.get(keys.INFORMED) & (offset.norm(dim=-1) > env.eps) & ~td.get("done")  # [B, K]
                inflows.append(inflow.flatten(2, -2).sum(2)[keep])  # [N_t, n]
                angles.append(torch.atan2(offset[..., 1], offset[..., 0])[keep])
            td = step_mdp(env.step(td), keep_other=True)
    return torch.cat(inflows), torch.cat(angles)


def intent_alignment(inflow: torch.Tensor, goal_angle: torch.Tensor, *, generator: torch.Generator,
                     permutations: int) -> dict:
    """How well the inflow's direction follows the goal's, up to a fixed rotation (s = +1) or
    reflection (s = -1): R = max_s |mean exp(i (angle(c) - s alpha))| (1: exactly, ~0: no
    relation); its permutation p-value (goal angles shuffled); and the share of samples whose
    goal direction, read from the inflow by the best fit, is within 45 degrees (chance 1/4)."""
    theta = torch.atan2(inflow[:, 1], inflow[:, 0]).double()
    alpha = goal_angle.double()

    def fit(a: torch.Tensor) -> tuple[float, int, float]:
        best = None
        for s in (1, -1):
            z = torch.polar(torch.ones_like(theta), theta - s * a).mean()
            if best is None or z.abs() > best[0]:
                best = (z.abs().item(), s, z.angle().item())
        return best

    r, s, phi = fit(alpha)
    null = torch.tensor([fit(alpha[torch.randperm(len(alpha), generator=generator)])[0]
                         for _ in range(permutations)])
    read = s * (theta - phi)  # the goal direction read from the inflow
    error = torch.remainder(read - alpha + math.pi, 2 * math.pi) - math.pi
    return {"R": r, "reflection": s == -1, "rotation_deg": math.degrees(phi),
            "p_value": (1 + (null >= r).sum().item()) / (1 + permutations),
            "within_45": (error.abs() <= SECTOR).double().mean().item(), "samples": len(alpha)}


def _plot_intent(inflow: torch.Tensor, goal_angle: torch.Tensor, result: dict, path: Path) -> Path:
    theta = torch.atan2(inflow[:, 1], inflow[:, 0])
    fig, ax = plt.subplots(figsize=(4.5, 4.5), constrained_layout=True)
    ax.scatter(torch.rad2deg(goal_angle), torch.rad2deg(theta), s=2, alpha=0.2)
    ax.set(xlabel="goal direction from the agent [deg]", ylabel="direction of its summed inflow [deg]",
           xlim=(-180, 180), ylim=(-180, 180),
           title=f"n = 2, uninformed agents, K = {INTENT_K}: R = {result['R']:.2f}")
    return save(fig, path, dpi=100)


def run(out_dir: Path, settings: Settings) -> dict:
    t0 = time.perf_counter()
    trials = QUICK_TRIALS if settings.quick else FULL_TRIALS
    paths = {label: settings.checkpoints[label] for label in LEARNED}
    rows = evaluate_labelled(task=TASK, policies={"centralized": "centralized", **{b: b for b in BASELINES}, **paths},
                             trials_per_k=trials, seed=settings.seed, progress=settings.progress,
                             workers=settings.workers,
                             env_kwargs={"horizon": QUICK_HORIZON} if settings.quick else None)
    folder = Path(out_dir) / NAME
    perf = plot_with_intervals(rows, folder / "performance.png", policies=POLICIES, time_name=get_task(TASK).time_name,
                               title=f"guided navigation (2 informed agents), seed {settings.seed}")
    k, swarms, steps = (10, 2, 10) if settings.quick else (INTENT_K, INTENT_SWARMS, INTENT_STEPS)
    inflow, angle = inflow_samples(paths["learned_gn_n2"], num_agents=k, swarms=swarms, steps=steps,
                                   seed=settings.seed)
    generator = torch.Generator().manual_seed(settings.seed)
    intent = intent_alignment(inflow, angle, generator=generator, permutations=20 if settings.quick else PERMUTATIONS)
    intent.update(num_agents=k, swarms=swarms, steps=steps)
    figure = _plot_intent(inflow, angle, intent, folder / "intent.png")
    return {
        "title": TITLE, "rows": rows, "policies": POLICIES, "seed": settings.seed, "trials_per_k": trials,
        "intent": intent, "figures": [str(perf.relative_to(out_dir)), str(figure.relative_to(out_dir))],
        "checkpoints": [checkpoint_info(p) for p in paths.values()], "wall_s": time.perf_counter() - t0,
    }


def markdown(data: dict) -> str:
    intent = data["intent"]
    return (
        f"K agents start connected (disc, rendezvous density); a goal lies two start radii from the centroid; "
        f"only 2 agents, drawn per episode, observe its bin; done when every agent is within 0.5 of it. "
        f"Expert: everyone heads for the goal by the connectivity shield's allowed actions. Without messages: "
        f"`local`, informed agents head for the goal, the others for their neighbours' mean; `flocking`, cohesion "
        f"plus alignment with the neighbours' velocities, informed agents pulled to the goal. Learned policies: DAgger "
        f"on K = 10 (`swarm_rl/configs/guided_navigation.yaml`, `comm_size` n), most likely action. Evaluation "
        f"seed {data['seed']}, paired initial states per K. Cells: CR [95% Wilson] / mean t_GN [95% t-interval].\n\n"
        + markdown_table(data["rows"], data["policies"])
        + f"\n\nIntent vector (n = 2, K = {intent['num_agents']}, {intent['swarms']} swarms x {intent['steps']} "
          f"steps, {intent['samples']} uninformed agent-steps): alignment of the summed inflow's direction with "
          f"the goal's R = {intent['R']:.2f} (permutation p = {intent['p_value']:.3g}; best fit a "
          f"{'reflection' if intent['reflection'] else 'rotation'} by {intent['rotation_deg']:.0f} deg); the goal "
          f"direction read from the inflow is within 45 deg in {100 * intent['within_45']:.0f}% of the samples "
          f"(chance 25%).\n\n"
        + "\n\n".join(f"![{Path(f).stem}]({f})" for f in data["figures"]) + "\n"
    )


def claims(data: dict) -> list[dict]:
    rows, fig = data["rows"], data["figures"][0]
    ks = sorted({r["num_agents"] for r in rows})
    rivals = [*BASELINES, "learned_gn_n0"]
    won, verdict = beats_all(rows, "learned_gn_n25", rivals)
    intent = data["intent"]
    cr = {p: ", ".join(f"{cell(rows, p, k)['convergence_rate']:.0f}" for k in ks) for p in POLICIES}
    return [
        {"claim": "Guided navigation (beyond the paper): the learned n = 25 policy beats the laws without "
                  "messages (local, flocking) and the learned policy without messages (n = 0) at every K.",
         "verdict": verdict,
         "evidence": f"CR % at K = {ks}: " + "; ".join(f"{p} {cr[p]}" for p in POLICIES)
                     + "; n = 25 beats " + ", ".join(f"{b} at K = {won[b]}" for b in rivals) + BEATS_RULE,
         "figure": fig},
        {"claim": "Guided navigation: the n = 2 policy's inflow points to the goal (the paper's intent vector).",
         "verdict": "holds" if intent["p_value"] < 0.01 and intent["within_45"] >= 0.5
         else "partly" if intent["p_value"] < 0.01 else "does not hold",
         "evidence": f"R = {intent['R']:.2f}, p = {intent['p_value']:.3g}, goal read within 45 deg in "
                     f"{100 * intent['within_45']:.0f}% (chance 25%); holds: p < 0.01 and >= 50%",
         "figure": data["figures"][1]},
    ]
