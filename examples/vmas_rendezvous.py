"""Drive VMAS agents with a swarm-rl rendezvous policy (needs ``pip install swarm-rl[vmas]``).

    python examples/vmas_rendezvous.py --checkpoint checkpoints/rendezvous_n25.pt --agents 20 --envs 8

The VMAS scenario (``swarm_rl.interop.vmas.RendezvousScenario``) integrates the forces;
this package's transforms turn its positions into neighbour bins (and the observation blocks
the checkpoint reads) and the policy's discrete waypoint into a PD force. ``--policy expert`` drives with the centralized SEC expert's
labels instead, for comparison. Prints the rendezvous step of every swarm.
"""

from __future__ import annotations

import argparse

import torch
from torchrl.envs.utils import step_mdp

from swarm_rl import keys
from swarm_rl.interop.vmas import make_vmas_rendezvous, vmas_observe, vmas_policy


def expert(td):
    return td.set(keys.ACTION, td.get(keys.EXPERT_ACTION))


def main(argv: list[str] | None = None) -> list[float]:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", default="checkpoints/rendezvous_n25.pt")
    parser.add_argument("--policy", choices=["learned", "expert"], default="learned")
    parser.add_argument("--agents", type=int, default=10)
    parser.add_argument("--envs", type=int, default=4)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)

    observe = vmas_observe(args.checkpoint) if args.policy == "learned" else []
    env = make_vmas_rendezvous(num_agents=args.agents, num_envs=args.envs, seed=args.seed,
                               expert_labels=args.policy == "expert", observe=observe)
    policy = vmas_policy(args.checkpoint) if args.policy == "learned" else expert
    times = torch.full((args.envs,), float("nan"))
    td = env.reset()
    with torch.no_grad():
        for t in range(1, args.steps + 1):
            td = env.step(policy(td))
            done = td.get(("next", "done")).reshape(-1) & times.isnan()
            times[done] = float(t)
            if not times.isnan().any():
                break
            td = step_mdp(td)
    reached = times[~times.isnan()]
    print(f"VMAS rendezvous, {args.policy} policy, K = {args.agents}: "
          f"{len(reached)}/{args.envs} swarms met within {args.steps} steps"
          + (f", mean t_RV = {reached.mean():.1f}" if len(reached) else ""))
    print("t_RV per swarm:", [None if v != v else int(v) for v in times.tolist()])
    return times.tolist()


if __name__ == "__main__":
    main()
