"""Where particle-assignment policies stop short: the uncovered targets at the horizon.

Runs each policy (checkpoints, laws, ``guard:NAME``) on the same seeded starts, most likely
action, and for every trial that has not covered every target by the horizon looks at its
last state: each uncovered target's nearest agent (how far; is it a *keeper*, the nearest
agent on some target it covers, which cannot leave without uncovering it) and the nearest
*free* agent (one that keeps nothing). Prints one line per policy and, with ``--json``,
writes them with the machine.

    python benchmarks/assignment_deadlocks.py --policies checkpoints/particle_assignment_n25_counts.pt \\
        --agents 50 --trials 25 --seed 1000 --json deadlocks.json
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from results_file import machine, write  # noqa: E402

NEAR = 0.45  # an uncovered target this close to an agent: one step from being covered


def uncovered_targets(positions: torch.Tensor, targets: torch.Tensor, eps: float) -> list[dict]:
    """Each uncovered target of one state (positions [K, 2], targets [M, 2]): the distance of
    its nearest agent, whether that agent keeps a target, and the nearest free agent's distance."""
    d = torch.cdist(positions, targets)  # [K, M]
    covers = d < eps
    closest = torch.where(covers, d, torch.inf).amin(0)  # [M] the nearest coverer's distance
    keeper = (covers & (d == closest)).any(1)  # [K]
    out = []
    for m in (~covers.any(0)).nonzero().flatten().tolist():
        nearest = int(d[:, m].argmin())
        free = d[~keeper, m]
        out.append({"nearest": float(d[nearest, m]), "nearest_keeps": bool(keeper[nearest]),
                    "nearest_free": float(free.min()) if len(free) else float("inf")})
    return out


def summary(policy: str, *, num_agents: int, trials: int, seed: int) -> dict:
    from swarm_rl.evaluation import run_episodes
    from swarm_rl.evaluation.policies import policy_observation, resolve_policy
    from swarm_rl.tasks import make_env

    env = make_env("particle_assignment", num_agents=num_agents, batch_size=[trials], seed=seed,
                   expert_labels=False, **policy_observation([policy]))
    episodes = run_episodes(env, resolve_policy(policy, env), record=True)
    last = episodes.frames[-1]
    failed = episodes.times.isnan().nonzero().flatten().tolist()
    targets = [t for b in failed for t in uncovered_targets(last["state", "positions"][b], last["state", "targets"][b],
                                                          env.eps)]
    near = [t for t in targets if t["nearest"] <= NEAR]
    return {"policy": policy, "num_agents": num_agents, "trials": trials, "seed": seed, "failed": len(failed),
            "uncovered": len(targets), "near": len(near), "near_keeper": sum(t["nearest_keeps"] for t in near),
            "free_out_of_sight": sum(t["nearest_free"] > env.d_lim for t in targets), "d_lim": env.d_lim,
            "near_limit": NEAR}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policies", required=True, help="comma-separated policy names or checkpoint files")
    parser.add_argument("--agents", type=int, default=50)
    parser.add_argument("--trials", type=int, default=25)
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--json", default=None, help="write the rows and the machine here")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    about, rows = machine(), []
    for policy in args.policies.split(","):
        row = summary(policy, num_agents=args.agents, trials=args.trials, seed=args.seed)
        rows.append(row)
        print(f"{policy}: {row['failed']} of {row['trials']} trials short; {row['uncovered']} uncovered targets, "
              f"{row['near']} within {NEAR} of an agent ({row['near_keeper']} of those a keeper); the nearest free "
              f"agent out of sight (> d_lim) for {row['free_out_of_sight']}")
    write(args.json, rows, about)


if __name__ == "__main__":
    main()
