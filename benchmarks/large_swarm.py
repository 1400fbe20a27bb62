"""A learned rendezvous policy on a large swarm: the cost of a step as the swarm closes in.

Runs a checkpoint's policy (deterministic actions) on ``B`` swarms of ``K`` agents with the
sparse neighbour layout, one torch thread, and prints every ``--every`` steps the swarm
diameter, the mean and the largest degree (``D``, the neighbour lists' width), the time of
the env step and of the policy (observation to action, messages routed) and the peak RSS.
A swarm that has met is a complete graph, so the cost grows with the degree; the run stops
at the goal of every swarm, at ``--steps``, or once ``D`` passes ``--max-degree``.

    python benchmarks/large_swarm.py --agents 1000 --batch 4
    python benchmarks/large_swarm.py --agents 10000 --batch 1 --steps 300
"""

from __future__ import annotations

import argparse
import platform
import resource
import time

import torch
from torchrl.envs import Compose, InitTracker, TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

from swarm_rl import allocator, keys, numerics
from swarm_rl.tasks import make_env
from swarm_rl.evaluation.policies import load_learned_policy, policy_observation
from swarm_rl.modules.policy import make_primer


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default="checkpoints/rendezvous_n25.pt")
    parser.add_argument("--agents", type=int, default=1000)
    parser.add_argument("--batch", type=int, default=1)
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--every", type=int, default=25, help="print a row every this many steps")
    parser.add_argument("--max-degree", type=int, default=2000, help="stop once D passes this")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    numerics.pin()
    allocator.keep_freed_memory()  # as the CLI does
    torch.set_num_threads(1)
    print(f"machine: {platform.machine()}, python {platform.python_version()}, 1 torch thread; "
          f"{args.checkpoint}, K = {args.agents}, B = {args.batch}, neighbours = sparse")

    start = time.perf_counter()
    env = make_env("rendezvous", num_agents=args.agents, batch_size=[args.batch], seed=args.seed,
                   expert_labels=False, neighbours="sparse", **policy_observation([args.checkpoint]))
    actor = load_learned_policy(args.checkpoint, env)
    env = TransformedEnv(env, Compose(InitTracker(), make_primer(actor.module[0].net, args.agents)))
    td = env.reset()
    print(f"reset {time.perf_counter() - start:.2f} s (with the checkpoint's load)")
    print("| step | diameter (max over swarms) | met | mean degree | D | env ms | policy ms | peak RSS MiB |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|")
    met = torch.zeros(args.batch, dtype=torch.bool)
    env_s = policy_s = 0.0
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        for t in range(1, args.steps + 1):
            tic = time.perf_counter()
            td = actor(td)
            toc = time.perf_counter()
            td = env.step(td)
            policy_s, env_s = policy_s + toc - tic, env_s + time.perf_counter() - toc
            met |= td["next", keys.TERMINATED].reshape(-1)
            td = step_mdp(td, keep_other=True)
            width = td[keys.NEIGHBOURS].shape[-1]
            last = met.all() or t == args.steps or width > args.max_degree
            if t % args.every == 0 or last:
                degree = (td[keys.NEIGHBOURS] < args.agents).sum(-1).float().mean().item()
                steps = args.every if t % args.every == 0 else t % args.every
                rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
                print(f"| {t} | {td[keys.DIAMETER].max().item():.1f} | {int(met.sum())}/{args.batch} | "
                      f"{degree:.1f} | {width} | {1e3 * env_s / steps:.1f} | {1e3 * policy_s / steps:.1f} | "
                      f"{rss:.0f} |", flush=True)
                env_s = policy_s = 0.0
            if last:
                break


if __name__ == "__main__":
    main()
