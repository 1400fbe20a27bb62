"""One robot's loop with an exported swarm-rl agent: observe, act, send, receive.

The robot needs only the program written by ``swarm-rl export CHECKPOINT --out agent.pt2``
(or ``--out agent.pt`` for TorchScript), its metadata ``agent.pt2.json`` and torch. Every
robot runs the same program; one cycle of robot ``i`` is

1. **observe**: the positions of the other robots relative to its own (from its sensors,
   in a frame whose x axis all robots share, e.g. from a compass), kept within ``d_lim``,
   each put in a radial bin (bin 0: closer than ``r_in``; bin ``1 + k``: ring sector ``k``,
   centred on the angle ``k * 360 / num_sectors`` degrees); the observation is the count
   per bin (particle assignment: then covered and uncovered targets per bin, ``3P``), then
   the further blocks the policy was trained with (``agent_ranges``: per bin, the distance
   of the farthest neighbour in it, in steps of ``d_lim / 16`` rounded up; ``previous_action``:
   the robot's own last action, one-hot; particle assignment's ``target_ranges``: per bin,
   the distance of the nearest uncovered target, in the same steps, and ``kept_targets``:
   per bin, the targets it covers with no neighbour closer to them);
2. **act**: the program maps (observation, inflow) to the probabilities of the ``P``
   actions and the outflow ``[P, n]``; the robot takes the most likely action, a waypoint
   at ``action_centres[action]`` from its position (action 0 holds). Behind the
   connectivity shield (``<stem>.shield<suffix>``, on by default) it takes the most likely
   action that cannot break a link to a neighbour it sees, from its own velocity and the
   neighbours' relative positions and velocities: the action of ``shield:CHECKPOINT``;
3. **send**: to every neighbour ``j``, the outflow row of the bin ``j`` lies in;
4. **receive**: it files the message of each neighbour under the bin in which it saw that
   neighbour at step 1 and averages per bin (an empty bin receives zeros): this is the
   rule of ``swarm_rl/modules/routing.py``, ``inflow[p] = mean over the neighbours j in
   bin p of what j sent``; with ``aggregate = "sum"`` the ``P`` means are summed into one
   vector of ``n``. The result is the inflow of the next cycle (zeros at the first).

Run it:

    python examples/onboard_agent.py agent.pt2                   # one cycle on a made-up scene
    python examples/onboard_agent.py agent.pt2 --simulate --agents 20 \\
        --checkpoint checkpoints/rendezvous_n25.pt                # K robot loops over the env

``--simulate`` (which needs swarm_rl for the world, not for the robots) runs ``K`` of these
loops side by side in the task's environment, the environment only moving the robots to
their waypoints, and with ``--checkpoint`` also runs the TorchRL actor of the checkpoint
(behind ``swarm_rl.deploy.ConnectivityShield`` unless ``--no-shield``) on the same states
and counts the steps where any robot's action differs from the actor's.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import torch

RANGE_STEPS = 16  # the agent_ranges block's steps per d_lim (swarm_rl.core.blocks.RANGE_STEPS)


def load_program(path: str | Path, kind: str) -> torch.nn.Module:
    """A ``.pt2`` (``kind`` export) or TorchScript program."""
    if kind == "export":
        return torch.export.load(str(path)).module()
    if kind == "torchscript":
        return torch.jit.load(str(path))
    raise ValueError(f"this example runs .pt2 and TorchScript programs; run {kind!r} ones with their runtime")


def load_agent(program: str | Path) -> tuple[torch.nn.Module, dict]:
    """The exported program and its metadata (``<program>.json``)."""
    meta = json.loads(Path(f"{program}.json").read_text())
    return load_program(program, meta["program"]["format"]), meta


def load_shield(program: str | Path, meta: dict) -> torch.nn.Module:
    """The connectivity shield exported beside ``program``."""
    if not meta.get("shield"):
        raise ValueError(f"{program}.json names no shield program; export the checkpoint again")
    return load_program(Path(program).with_name(meta["shield"]["file"]), meta["shield"]["format"])


def radial_bins(relative: torch.Tensor, *, r_in: float, num_sectors: int) -> torch.Tensor:
    """Bin of each relative position, as in ``swarm_rl.core.geometry.radial_bins``.

    relative [M, 2] float32 -> [M] int64 in 0 .. num_sectors
    """
    dx, dy = relative[:, 0], relative[:, 1]
    turns = torch.atan2(dy, dx) * (num_sectors / (2 * math.pi)) + 0.5  # sector k centred on k turns
    turns = torch.where(turns < 0, turns + num_sectors, turns)
    sector = turns.long().clamp(max=num_sectors - 1)
    return torch.where(dx * dx + dy * dy < r_in * r_in, 0, sector + 1)


class OnboardAgent:
    """The state and the four steps of one robot (``neighbours`` are keyed by robot id)."""

    def __init__(self, program: str | Path, *, shield: bool = True):
        self.program, self.meta = load_agent(program)
        self.shield = load_shield(program, self.meta) if shield else None
        m = self.meta
        self.p, self.n, self.d_lim = m["num_bins"], m["comm_size"], m["d_lim"]
        self.centres = torch.tensor(m["action_centres"], dtype=torch.float32)  # [P, 2]
        self.inflow = torch.zeros(m["inflow_shape"])  # recurrent: zeros at the first cycle
        self.bins: dict[int, int] = {}  # bin of every visible neighbour at the last observation
        self.offsets = torch.zeros(0, 2)  # their relative positions, by id
        self.outflow = torch.zeros(self.p, self.n)
        self.shield_changed = False  # did the shield replace the last action?
        self.previous = 0  # the last action taken ("hold" before the first)

    def _binned(self, relative: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """relative [M, 2] -> visible [M] bool, bins [M] int64"""
        visible = (relative * relative).sum(-1) <= self.d_lim * self.d_lim
        return visible, radial_bins(relative, r_in=self.meta["r_in"], num_sectors=self.meta["num_sectors"])

    def observe(self, neighbours: dict[int, torch.Tensor], targets: torch.Tensor | None = None,
                covered: torch.Tensor | None = None, goal: torch.Tensor | None = None) -> torch.Tensor:
        """neighbours {id: relative position [2]}; targets [T, 2] relative, covered [T] bool
        (particle assignment); goal [2] relative, or None for a robot that does not know it
        (guided navigation) -> observation [obs_dim], block by block as the metadata lists them"""
        ids = sorted(neighbours)
        relative = torch.stack([neighbours[j] for j in ids]) if ids else torch.zeros(0, 2)
        visible, bins = self._binned(relative)
        self.bins = {j: int(b) for j, b, v in zip(ids, bins, visible) if v}
        self.offsets = relative[visible]
        if targets is not None:
            seen, target_bins = self._binned(targets)
        blocks = []
        for block in self.meta["observation_blocks"]:
            if block == "agents":
                blocks.append(torch.bincount(bins[visible], minlength=self.p))
            elif block in ("covered_targets", "uncovered_targets"):
                group = covered if block == "covered_targets" else ~covered
                blocks.append(torch.bincount(target_bins[seen & group], minlength=self.p))
            elif block == "agent_ranges":  # farthest visible neighbour per bin, in d_lim / 16 steps
                distance = (relative[visible] * relative[visible]).sum(-1).sqrt()
                steps = torch.ceil(distance * RANGE_STEPS / self.d_lim).clamp(1, RANGE_STEPS)
                blocks.append(torch.zeros(self.p + 1).scatter_reduce(0, bins[visible], steps, "amax")[: self.p])
            elif block == "target_ranges":  # nearest uncovered target per bin, in d_lim / 16 steps
                free = seen & ~covered
                distance = (targets[free] * targets[free]).sum(-1).sqrt()
                steps = torch.ceil(distance * RANGE_STEPS / self.d_lim).clamp(1, RANGE_STEPS)
                nearest = torch.full((self.p + 1,), RANGE_STEPS + 1.0).scatter_reduce(0, target_bins[free], steps,
                                                                                       "amin")[: self.p]
                blocks.append(torch.where(nearest > RANGE_STEPS, 0.0, nearest))
            elif block == "kept_targets":  # targets within eps that no neighbour is closer to
                own = (targets * targets).sum(-1)  # [T]
                gap = targets.unsqueeze(0) - self.offsets.unsqueeze(1)  # [N, T, 2] from each neighbour seen
                others = (gap * gap).sum(-1).amin(0) if len(self.offsets) else torch.full_like(own, math.inf)
                kept = seen & (own < self.meta["eps"] ** 2) & (own <= others)
                blocks.append(torch.bincount(target_bins[kept], minlength=self.p))
            elif block == "previous_action":
                blocks.append(torch.nn.functional.one_hot(torch.tensor(self.previous), self.p))
            elif block == "goal":  # the goal's bin at any distance, one-hot; zeros when unknown
                one_hot = torch.zeros(self.p, dtype=torch.int64)
                if goal is not None:
                    one_hot[radial_bins(goal.view(1, 2), r_in=self.meta["r_in"], num_sectors=self.meta["num_sectors"])] = 1
                blocks.append(one_hot)
            else:
                raise ValueError(f"this example builds the blocks agents, covered_targets, uncovered_targets, goal, "
                                 f"agent_ranges, previous_action, target_ranges and kept_targets; "
                                 f"the program's task {self.meta['task']!r} observes {block!r}")
        return torch.cat(blocks).float()

    def observed(self, observation: torch.Tensor, neighbour_bins: torch.Tensor) -> torch.Tensor:
        """Step 1 done by a simulator that bins for the robot (``examples/pettingzoo_agent.py``):
        observation [obs_dim], neighbour_bins [K] (bin of robot j, P where unseen) -> observation"""
        self.bins = {j: int(b) for j, b in enumerate(neighbour_bins.tolist()) if b < self.p}
        return observation

    def act(self, observation: torch.Tensor, velocity: torch.Tensor | None = None,
            velocities: dict[int, torch.Tensor] | None = None) -> tuple[int, torch.Tensor]:
        """observation [obs_dim]; behind the shield also the robot's velocity [2] and
        {id: velocity [2]} of the neighbours seen at the last observation -> the action
        and its waypoint relative to the robot [2]"""
        probs, self.outflow = self.program(observation, self.inflow)  # [P], [P, n]
        action = int(probs.argmax())
        if self.shield is not None:
            if velocity is None or velocities is None:
                raise ValueError("behind the shield, act needs the robot's velocity and its neighbours' velocities")
            seen = sorted(self.bins)  # the order of self.offsets
            neighbour_velocities = torch.stack([velocities[j] for j in seen]) if seen else torch.zeros(0, 2)
            shielded = int(self.shield(probs, velocity, self.offsets, neighbour_velocities,
                                       torch.ones(len(seen), dtype=torch.bool)))
            self.shield_changed, action = shielded != action, shielded
        self.previous = action
        return action, self.centres[action]

    def send(self) -> dict[int, torch.Tensor]:
        """{neighbour id: message [n]}: the outflow of the bin each neighbour lies in."""
        return {j: self.outflow[b] for j, b in self.bins.items()}

    def receive(self, inbox: dict[int, torch.Tensor]) -> torch.Tensor:
        """{sender id: message [n]} -> the next inflow (per-bin means of visible senders)."""
        total, count = torch.zeros(self.p, self.n), torch.zeros(self.p)
        heard = [(self.bins[j], inbox[j]) for j in sorted(inbox) if j in self.bins]  # by id: fixed sums
        if self.meta["self_messages"]:  # the robot also hears its own bin-0 outflow
            heard.append((0, self.outflow[0]))
        for b, message in heard:
            total[b] += message
            count[b] += 1
        inflow = total / count.clamp_min(1).unsqueeze(-1)  # [P, n]
        self.inflow = inflow.sum(0) if self.meta["aggregate"] == "sum" else inflow
        return self.inflow


def demo(program: str, *, shield: bool = True) -> None:
    """One cycle of one robot with three neighbours (and no messages yet)."""
    robot = OnboardAgent(program, shield=shield)
    neighbours = {1: torch.tensor([0.5, 0.1]), 2: torch.tensor([-0.3, 0.6]), 3: torch.tensor([1.4, 0.0])}
    velocities = {1: torch.tensor([0.3, 0.0]), 2: torch.tensor([0.0, 0.2]), 3: torch.tensor([0.0, 0.0])}
    targets = torch.tensor([[0.2, -0.4], [-0.8, -0.2]])
    covered = torch.tensor([False, True])
    observation = robot.observe(neighbours, targets, covered)
    action, waypoint = robot.act(observation, torch.zeros(2), velocities)
    print(f"task {robot.meta['task']}: P = {robot.p} actions, n = {robot.n} message values per bin")
    print(f"observation {observation.tolist()} (robot 3 is beyond d_lim = {robot.d_lim})")
    print(f"action {action}: waypoint {waypoint.tolist()} from here")
    if robot.shield is not None:
        print(f"the connectivity shield {'replaced' if robot.shield_changed else 'kept'} the policy's action")
    print("sends " + ", ".join(f"robot {j}: outflow[{b}]" for j, b in robot.bins.items()))


def swarm_cycle(robots: list[OnboardAgent], positions: torch.Tensor, targets: torch.Tensor | None = None,
                covered: torch.Tensor | None = None, goal: torch.Tensor | None = None,
                informed: torch.Tensor | None = None, velocities: torch.Tensor | None = None,
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """One cycle of every robot, the radio delivering each message to its addressee.

    positions [K, 2], targets [T, 2], covered [T], goal [2], informed [K] bool, velocities
    [K, 2] (the world; velocities for robots behind the shield) ->
    observations [K, obs_dim], actions [K], next inflows [K, *inflow_shape]
    """
    observations, actions = [], []
    for i, robot in enumerate(robots):
        neighbours = {j: positions[j] - positions[i] for j in range(len(robots)) if j != i}
        knows = goal is not None and bool(informed[i])
        observations.append(robot.observe(neighbours, None if targets is None else targets - positions[i], covered,
                                          goal - positions[i] if knows else None))
        sensed = (None, None) if velocities is None else (velocities[i], dict(enumerate(velocities)))
        actions.append(robot.act(observations[-1], *sensed)[0])
    outboxes = [robot.send() for robot in robots]
    inflows = [robot.receive({j: box[i] for j, box in enumerate(outboxes) if i in box})
               for i, robot in enumerate(robots)]
    return torch.stack(observations), torch.tensor(actions), torch.stack(inflows)


def _max_abs(x: torch.Tensor) -> float:
    return x.abs().max().item() if x.numel() else 0.0


def simulate(program: str, *, agents: int, seed: int, checkpoint: str | None = None,
             max_steps: int | None = None, shield: bool = True, start: str | None = None) -> dict:
    """``agents`` robot loops over the task's environment (from the start family ``start``,
    default the task's), optionally against the actor."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

    from swarm_rl import keys
    from swarm_rl.core.records import BinGeometry
    from swarm_rl.deploy import ConnectivityShield
    from swarm_rl.tasks import make_env
    from swarm_rl.evaluation.policies import load_learned_policy

    robots = [OnboardAgent(program, shield=shield) for _ in range(agents)]
    m = robots[0].meta
    geometry = BinGeometry.from_mapping(m, source=f"{program}.json").as_dict()
    env = make_env(m["task"], num_agents=agents, batch_size=[1], seed=seed, expert_labels=False, **geometry,
                   **({} if m["eps"] is None else {"eps": m["eps"]}), **({} if start is None else {"start": start}),
                   observe=m.get("observe", []))
    actor = load_learned_policy(checkpoint, env) if checkpoint else None
    if actor is not None and shield:
        actor = ConnectivityShield(actor, env)
    td = env.reset()
    result = {"steps": 0, "goal_step": None, "action_mismatch_steps": 0, "max_observation_error": 0.0,
              "max_inflow_error": 0.0, "max_abs_inflow": 0.0, "shield_changes": 0}
    for t in range(1, (max_steps or env.horizon) + 1):
        s = td.get(keys.POSITIONS)[0]  # [K, 2] the world, as the robots' sensors see it
        targets = covered = goal = informed = None
        if keys.TARGETS in td.keys(True):  # particle assignment
            targets = td.get(keys.TARGETS)[0]  # [T, 2]
            d = targets.unsqueeze(0) - s.unsqueeze(1)  # [K, T, 2]
            covered = ((d * d).sum(-1) < m["eps"] * m["eps"]).any(0)  # [T]
        if keys.GOAL in td.keys(True):  # guided navigation: the informed robots know the goal
            goal, informed = td.get(keys.GOAL)[0], td.get(keys.INFORMED)[0]
        velocities = td.get(keys.VELOCITIES)[0] if shield else None
        observations, actions, inflows = swarm_cycle(robots, s, targets, covered, goal, informed, velocities)
        result["shield_changes"] += sum(robot.shield_changed for robot in robots)
        err = _max_abs(observations - td.get(keys.OBSERVATION)[0])
        result["max_observation_error"] = max(result["max_observation_error"], err)
        result["max_abs_inflow"] = max(result["max_abs_inflow"], _max_abs(inflows))
        if actor is not None:
            with set_exploration_type(ExplorationType.DETERMINISTIC):
                td = actor(td)
            result["action_mismatch_steps"] += int(not torch.equal(td.get(keys.ACTION)[0], actions))
            err = _max_abs(inflows - td.get(("next", *keys.MESSAGE))[0])
            result["max_inflow_error"] = max(result["max_inflow_error"], err)
        td.set(keys.ACTION, actions.unsqueeze(0))  # [1, K]: the robots move, not the actor
        td = step_mdp(env.step(td), keep_other=True)
        result["steps"] = t
        if td.get(keys.TERMINATED).item():
            result["goal_step"] = t
            break
    return result


def main(argv: list[str] | None = None) -> dict | None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("program", help="exported agent (.pt2 or TorchScript .pt), metadata in <program>.json")
    parser.add_argument("--simulate", action="store_true", help="run K robot loops in the task's environment")
    parser.add_argument("--agents", type=int, default=10, help="K for --simulate")
    parser.add_argument("--seed", type=int, default=0, help="seed of the initial state for --simulate")
    parser.add_argument("--checkpoint", help="with --simulate: compare with this checkpoint's TorchRL actor")
    parser.add_argument("--max-steps", type=int, default=None, help="with --simulate (default: the horizon)")
    parser.add_argument("--start", help="with --simulate: the start family (default: the task's)")
    parser.add_argument("--no-shield", action="store_true", help="the policy's own action, without the shield")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    if not args.simulate:
        demo(args.program, shield=not args.no_shield)
        return None
    result = simulate(args.program, agents=args.agents, seed=args.seed, checkpoint=args.checkpoint,
                      max_steps=args.max_steps, shield=not args.no_shield, start=args.start)
    print(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
