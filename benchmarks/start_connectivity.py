"""How often each start family draws a connected swarm, before the env's rejection sampling.

    python benchmarks/start_connectivity.py                       # K = 10, 50, 100, 200; 400 draws
    python benchmarks/start_connectivity.py --agents 10,1000 --draws 100 --json out.json

Each cell is the share of ``--draws`` raw draws of a family (``swarm_rl.envs.starts``, the
disc radius of the rendezvous env for that K, ``d_lim`` of the env) whose visibility graph
is connected. The env keeps only connected starts, so its rejection sampling needs about
the inverse of the share in rounds, and its starts are these shapes conditioned on being
connected. Draws are seeded (``--seed``), so the table repeats.
"""

from __future__ import annotations

import argparse

import torch

import results_file
from swarm_rl.core.geometry import is_connected, pairwise_squared_distances, visibility
from swarm_rl.envs.starts import START_OPTIONS, sample_start
from swarm_rl.tasks import make_env


def connected_share(start: str, k: int, draws: int, seed: int, *, radius: float, d_lim: float) -> float:
    generator = torch.Generator().manual_seed(seed)
    positions = sample_start(start, (draws, k), radius, generator, "cpu")
    adjacency = visibility(pairwise_squared_distances(positions), d_lim, exclude_self=True)
    return is_connected(adjacency).float().mean().item()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--agents", default="10,50,100,200", help="comma-separated K values")
    parser.add_argument("--draws", type=int, default=400, help="raw draws per family and K")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", help="also write the rows to this JSON file")
    args = parser.parse_args()
    try:
        agents = [int(v) for v in args.agents.split(",")]
    except ValueError:
        parser.error(f"--agents must be comma-separated integers, got {args.agents!r}")
    if args.draws < 1 or any(k < 2 for k in agents):
        parser.error("--draws must be >= 1 and every K >= 2")
    about, rows = results_file.machine(), []
    print("| K | " + " | ".join(START_OPTIONS) + " |")
    print("|---:|" + "---:|" * len(START_OPTIONS))
    for k in agents:
        env = make_env("rendezvous", num_agents=k, batch_size=[1], seed=args.seed)  # its radius and d_lim
        shares = {start: connected_share(start, k, args.draws, args.seed, radius=env.disc_radius_for(k),
                                         d_lim=env.d_lim) for start in START_OPTIONS}
        rows += [{"K": k, "start": start, "share": share, "draws": args.draws} for start, share in shares.items()]
        print(f"| {k} | " + " | ".join(f"{shares[s]:.2f}" for s in START_OPTIONS) + " |", flush=True)
    results_file.write(args.json, rows, about, seed=args.seed)


if __name__ == "__main__":
    main()
