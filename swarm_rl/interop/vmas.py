"""The learned rendezvous policy driving agents of a VMAS scenario.

``RendezvousScenario`` is a VMAS scenario with the package's setting: point agents without
collisions or drag, unit mass, starts uniform in a disc of radius ``sqrt(K / 10)`` with a
connected visibility graph, the episode done when the swarm diameter is within ``eps``.
It observes ``{"position", "velocity"}`` per agent. ``make_vmas_rendezvous`` wraps it in
torchrl's ``VmasEnv`` and composes this package's transforms on top:

    VmasEnv  ->  NeighbourGraph (bins + counts and the observation blocks, from the VMAS positions)
             ->  ExpertLabels (optional)
             ->  WaypointController (discrete waypoint -> PD force, VMAS's continuous action)
             ->  PreviousAction (when the policy reads its last action: it keeps the discrete one)

so that a checkpoint trained on :class:`~swarm_rl.tasks.RendezvousEnv` acts unchanged
(``vmas_policy``; ``make_vmas_rendezvous(observe=vmas_observe(checkpoint))`` appends the
observation blocks the checkpoint reads). Requires ``pip install swarm-rl[vmas]``.
"""

from __future__ import annotations

import math
from pathlib import Path

import torch
from torchrl.envs import Compose, TransformedEnv
from torchrl.envs.libs.vmas import VmasEnv
from vmas.simulator.core import Agent, Sphere, World
from vmas.simulator.scenario import BaseScenario

from swarm_rl.core.geometry import is_connected, pairwise_squared_distances, visibility
from swarm_rl.core.records import BinGeometry, Gains
from swarm_rl.modules.policy import make_actor
from swarm_rl.envs.checks import observation_blocks
from swarm_rl.transforms import ExpertLabels, NeighbourGraph, PreviousAction, WaypointController

AGENTS = "agents"
POSITION = (AGENTS, "observation", "position")
VELOCITY = (AGENTS, "observation", "velocity")
BIN_COUNTS = (AGENTS, "bin_counts")  # VMAS keeps ("agents", "observation") for its own dict


class RendezvousScenario(BaseScenario):
    """Rendezvous with the package's physics (scenario options: ``n_agents``, ``d_lim``,
    ``eps``, ``disc_radius``, ``u_max``, ``dt``; unknown options are rejected)."""

    def make_world(self, batch_dim: int, device: torch.device, **kwargs) -> World:
        self.n_agents = kwargs.pop("n_agents", 10)
        self.d_lim = kwargs.pop("d_lim", 1.0)
        self.eps = kwargs.pop("eps", 0.7)
        self.radius = kwargs.pop("disc_radius", 1.0) * math.sqrt(self.n_agents / 10)
        u_max = kwargs.pop("u_max", 3.0)
        dt = kwargs.pop("dt", 0.1)
        if kwargs:
            raise ValueError(f"unknown RendezvousScenario options: {', '.join(sorted(kwargs))}")
        world = World(batch_dim, device, dt=dt, substeps=1, drag=0.0)
        for i in range(self.n_agents):
            world.add_agent(Agent(name=f"agent_{i}", collide=False, shape=Sphere(radius=0.03),
                                  u_range=u_max * (1 + 1e-4), mass=1.0))  # the norm clip binds; margin for rounding
        return world

    def _sample(self, n: int) -> torch.Tensor:
        """[n, K, 2] starts uniform in the disc, resampled until the graph is connected."""
        device = self.world.device
        out = torch.empty(n, self.n_agents, 2, device=device)
        pending = torch.ones(n, dtype=torch.bool, device=device)
        while pending.any():
            m = int(pending.sum())
            r = self.radius * torch.rand(m, self.n_agents, device=device).sqrt()
            theta = 2 * math.pi * torch.rand(m, self.n_agents, device=device)
            candidate = torch.stack([r * theta.cos(), r * theta.sin()], dim=-1)
            adjacency = visibility(pairwise_squared_distances(candidate), self.d_lim, exclude_self=True)
            ok = is_connected(adjacency) & (self._diameter(candidate) > self.eps)
            rows = pending.nonzero().squeeze(-1)[ok]
            out[rows] = candidate[ok]
            pending[rows] = False
        return out

    def reset_world_at(self, env_index: int | None = None) -> None:
        positions = self._sample(self.world.batch_dim if env_index is None else 1)
        for i, agent in enumerate(self.world.agents):
            pos = positions[:, i] if env_index is None else positions[0, i]
            agent.set_pos(pos, batch_index=env_index)
            agent.set_vel(torch.zeros_like(pos), batch_index=env_index)

    @staticmethod
    def _diameter(positions: torch.Tensor) -> torch.Tensor:
        return pairwise_squared_distances(positions).flatten(-2).amax(-1).sqrt()

    def _positions(self) -> torch.Tensor:
        return torch.stack([agent.state.pos for agent in self.world.agents], dim=1)  # [B, K, 2]

    def observation(self, agent: Agent) -> dict[str, torch.Tensor]:
        return {"position": agent.state.pos, "velocity": agent.state.vel}

    def reward(self, agent: Agent) -> torch.Tensor:
        return torch.where(self.done(), 0.0, -1.0)  # a step penalty until rendezvous, shared

    def done(self) -> torch.Tensor:
        return self._diameter(self._positions()) <= self.eps


def make_vmas_rendezvous(
    *,
    num_agents: int,
    num_envs: int = 1,
    seed: int = 0,
    max_steps: int = 500,
    expert_labels: bool = False,
    geometry: BinGeometry = BinGeometry(),
    gains: Gains = Gains(),
    observe=(),
    device: str = "cpu",
) -> TransformedEnv:
    """A VMAS rendezvous env that the package's policies can drive (batch ``[num_envs]``):
    the bins of ``geometry``, the waypoint controller of ``gains`` (VMAS integrates it), and
    the observation blocks ``observe`` after the counts, as :class:`~swarm_rl.tasks.RendezvousEnv`
    with the same ``observe`` emits them."""
    blocks = observation_blocks(observe)
    base = VmasEnv(scenario=RendezvousScenario(), num_envs=num_envs, continuous_actions=True,
                   max_steps=max_steps, seed=seed, device=device, n_agents=num_agents, d_lim=geometry.d_lim,
                   u_max=gains.u_max, dt=gains.dt)
    transforms = [NeighbourGraph(geometry=geometry, positions_key=POSITION, observation_key=BIN_COUNTS,
                                 blocks=blocks)]
    if expert_labels:
        transforms.append(ExpertLabels(task="rendezvous", geometry=geometry, gains=gains, positions_key=POSITION))
    transforms.append(WaypointController(geometry=geometry, gains=gains, velocities_key=VELOCITY))
    if "previous_action" in blocks:
        transforms.append(PreviousAction(num_bins=geometry.num_bins))
    return TransformedEnv(base, Compose(*transforms))


def vmas_observe(checkpoint: str | Path) -> list[str]:
    """The observation blocks the checkpoint's policy reads (give them to
    ``make_vmas_rendezvous(observe=...)``; ``[]`` for a policy of the bin counts alone)."""
    from swarm_rl.io.checkpoint import POLICY_FIELDS, load, observed_blocks

    return observed_blocks(load(checkpoint, require=POLICY_FIELDS))


def vmas_policy(checkpoint: str | Path, *, geometry: BinGeometry = BinGeometry()):
    """The checkpoint's rendezvous policy, reading what ``make_vmas_rendezvous`` writes (with
    the same ``geometry`` and ``observe=vmas_observe(checkpoint)``; a mismatch is a clear error)."""
    from swarm_rl.io.checkpoint import POLICY_FIELDS, build_net, check_compatible, load, observed_blocks

    payload = load(checkpoint, require=POLICY_FIELDS)
    p = geometry.num_bins
    obs_dim = p * (1 + len(observed_blocks(payload)))
    check_compatible(payload, task="rendezvous", num_bins=p, obs_dim=obs_dim, geometry=geometry)
    return make_actor(build_net(payload), observation_key=BIN_COUNTS)
