"""Every agent of a PettingZoo swarm runs the exported agent program; this script is the radio.

    swarm-rl export checkpoints/rendezvous_n25.pt --out agent.pt2
    python examples/pettingzoo_agent.py agent.pt2 --agents 20 --seed 0

The environment is ``swarm_rl.interop.pettingzoo.parallel_env`` of the program's task and
binning geometry (from ``agent.pt2.json``). Each cycle, every live agent

1. takes its bin counts (``observation``) and the bin of each visible neighbour
   (``neighbour_bins``: agent ``j`` in bin ``b``, ``P`` when unseen) from its PettingZoo
   observation: the env has done the robot's sensing;
2. acts: the program of ``examples/onboard_agent.py`` maps (counts, inflow) to the action
   probabilities and the outflow; the agent takes the most likely action (the policy
   alone: a PettingZoo observation holds no neighbour velocities, which the connectivity
   shield of ``onboard_agent.py`` needs);
3. sends to every visible neighbour the outflow row of that neighbour's bin, which this
   script delivers;
4. receives: the messages averaged per bin are its inflow of the next cycle.

The actions go to ``env.step``; the script prints the step at which the swarm reached its
goal (or that it did not within the horizon or ``--max-steps``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from onboard_agent import OnboardAgent  # noqa: E402  (the robot's loop, next to this file)

from swarm_rl.interop.pettingzoo import parallel_env  # noqa: E402


def act(robots: dict[str, OnboardAgent], observations: dict) -> dict[str, int]:
    """Steps 1 and 2 for every live agent: {agent: PettingZoo observation} -> {agent: action}."""
    actions = {}
    for agent, obs in observations.items():
        robot = robots[agent]
        observation = robot.observed(torch.from_numpy(obs["observation"]), torch.from_numpy(obs["neighbour_bins"]))
        actions[agent] = robot.act(observation)[0]
    return actions


def exchange(robots: dict[str, OnboardAgent], ids: dict[str, int]) -> None:
    """Steps 3 and 4: every agent's messages reach the neighbours it addressed."""
    outboxes = {ids[agent]: robot.send() for agent, robot in robots.items()}  # {sender: {receiver: message}}
    for agent, robot in robots.items():
        me = ids[agent]
        robot.receive({sender: box[me] for sender, box in outboxes.items() if me in box})


def run(program: str, *, agents: int, seed: int, max_steps: int | None = None) -> dict:
    """One episode of ``agents`` program copies -> {"steps", "goal_step", "actions" [T, K]}."""
    robots = {f"agent_{j}": OnboardAgent(program, shield=False) for j in range(agents)}
    m = next(iter(robots.values())).meta
    env = parallel_env(task=m["task"], num_agents=agents, d_lim=m["d_lim"], r_in=m["r_in"],
                       num_sectors=m["num_sectors"], eps=m["eps"], observe=m.get("observe", []))
    ids = {agent: j for j, agent in enumerate(env.possible_agents)}
    observations, _ = env.reset(seed=seed)
    history, goal_step = [], None
    while env.agents and (max_steps is None or len(history) < max_steps):
        actions = act(robots, {agent: observations[agent] for agent in env.agents})
        exchange(robots, ids)
        observations, _, terminations, _, _ = env.step(actions)
        history.append([actions[agent] for agent in env.possible_agents])
        if any(terminations.values()):
            goal_step = len(history)
    return {"steps": len(history), "goal_step": goal_step, "actions": torch.tensor(history)}


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("program", help="exported agent (.pt2 or TorchScript .pt), metadata in <program>.json")
    parser.add_argument("--agents", type=int, default=20, help="K, the swarm's size")
    parser.add_argument("--seed", type=int, default=0, help="reset(seed=...) of the PettingZoo env")
    parser.add_argument("--max-steps", type=int, default=None, help="stop earlier than the env's horizon")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    result = run(args.program, agents=args.agents, seed=args.seed, max_steps=args.max_steps)
    if result["goal_step"] is None:
        print(f"{args.agents} agents: goal not reached in {result['steps']} steps")
    else:
        print(f"{args.agents} agents: goal reached in {result['goal_step']} steps")
    return result


if __name__ == "__main__":
    main()
