"""Guided navigation: the swarm must reach a goal that only a few of its agents know.

``K`` agents start connected (a start family at the rendezvous density); a goal point lies
``goal_distance`` start radii from the swarm's centroid, in a random direction. Only
``informed`` agents (default 2, drawn at random per episode) know it: each observes the
goal's bin (the radial bin of the goal's offset, at any distance) as a second block of
``P`` values, one-hot; everyone else sees zeros there. The episode is done when every agent
is within ``eps`` of the goal.

An uninformed agent cannot tell from what it sees where the goal is: only messages can
carry it there, hop by hop, from the informed agents. So this is a task that the policy
without communication (``n = 0``) cannot solve beyond the swarms its informed agents drag
along, which the paper's tasks are not.

Expert (centralized, knows the goal for every agent): every agent takes the action whose
waypoint is nearest the goal's offset among the actions that keep every protected
visibility link (:func:`~swarm_rl.core.links.link_keeping_actions`: the connectivity
shield's rule, so the expert never splits the swarm; "hold" is always allowed). Heading for
one point contracts the swarm, so the rule rarely binds; it slows an agent where it would
otherwise outrun a neighbour.

Baselines without messages: ``local``, informed agents head for the goal, the others for the
mean position of themselves and their visible neighbours (they follow the swarm); and
``flocking``, cohesion plus alignment with the neighbours' velocities, informed agents
pulled towards the goal (Couzin et al. 2005's few-leaders model, in this action space).
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDict
from torchrl.data import Binary, Unbounded

from swarm_rl import keys
from swarm_rl.core.geometry import nearest_action, radial_bins, squared_norm
from swarm_rl.envs._base import SwarmEnv
from swarm_rl.envs.checks import non_negative, positive
from swarm_rl.envs.starts import check_patch_of, check_start, sample_swarm
from swarm_rl.experts.laws import local_view, seen_values
from swarm_rl.tasks.rendezvous.laws import averaging_law
from swarm_rl.core.links import link_keeping_actions
from swarm_rl.tasks.base import CONFIG_DIR, LawSpec, Task

GAINS = ("d_lim", "dt", "kp", "kd", "u_max")  # what the expert's link rule needs of the env's records


# ----- the laws -----------------------------------------------------------------------
def guided_expert(positions: torch.Tensor, velocities: torch.Tensor, goal: torch.Tensor, graph: torch.Tensor,
                  centres: torch.Tensor, *, d_lim: float, dt: float, kp: float, kd: float,
                  u_max: float) -> torch.Tensor:
    """Every agent heads for the goal, by the allowed action (no protected link breaks)
    whose waypoint is nearest the goal's offset.

    positions, velocities [*B, K, 2], goal [*B, 2], graph: adjacency [*B, K, K] bool or
    neighbour lists [*B, K, D], centres [P, 2] -> [*B, K]
    """
    wanted = goal.unsqueeze(-2) - positions  # [*B, K, 2]
    gap = squared_norm(centres.to(wanted) - wanted.unsqueeze(-2))  # [*B, K, P]
    allowed = link_keeping_actions(positions, velocities, graph, centres, d_lim=d_lim, dt=dt, kp=kp, kd=kd,
                                   u_max=u_max)
    return gap.masked_fill(~allowed, math.inf).argmin(-1)


def local_law(positions: torch.Tensor, graph: torch.Tensor, goal: torch.Tensor, informed: torch.Tensor,
              centres: torch.Tensor) -> torch.Tensor:
    """Informed agents head for the goal; the others for the mean of themselves and their
    visible neighbours (:func:`~swarm_rl.tasks.rendezvous.averaging_law`). No messages.

    positions [*B, K, 2], graph [*B, K, K] bool or [*B, K, D], goal [*B, 2], informed
    [*B, K] bool, centres [P, 2] -> [*B, K]
    """
    to_goal = nearest_action(goal.unsqueeze(-2) - positions, centres)
    return torch.where(informed, to_goal, averaging_law(positions, graph, centres))


def flocking_law(positions: torch.Tensor, velocities: torch.Tensor, graph: torch.Tensor, goal: torch.Tensor,
                 informed: torch.Tensor, centres: torch.Tensor, *, lookahead: float = 1.0,
                 goal_weight: float = 1.0) -> torch.Tensor:
    """Flocking with a few informed agents (after Couzin et al., Nature 2005), no messages:
    every agent heads for the mean position of itself and its visible neighbours plus
    ``lookahead`` times their mean velocity (cohesion and alignment: a neighbour that moves
    drags the agent along); an informed agent adds a step of the ring's radius towards the
    goal. It reads the neighbours' velocities, which the learned policy does not observe.

    positions, velocities [*B, K, 2], graph [*B, K, K] bool or [*B, K, D], goal [*B, 2],
    informed [*B, K] bool, centres [P, 2] -> [*B, K]
    """
    relative, seen = local_view(positions, graph, None)  # [*B, K, N, 2], [*B, K, N]
    weights = seen.to(relative.dtype).unsqueeze(-1)
    count = weights.sum(-2)  # [*B, K, 1]
    cohesion = (relative * weights).sum(-2) / count
    alignment = (seen_values(velocities, graph) * weights).sum(-2) / count  # [*B, K, 2]
    towards = goal.unsqueeze(-2) - positions
    ring = centres.norm(dim=-1).max()
    pull = towards * (ring / towards.norm(dim=-1, keepdim=True).clamp_min(1e-9)).clamp(max=1.0)  # at most a ring step
    wanted = cohesion + lookahead * alignment + goal_weight * informed.unsqueeze(-1) * pull
    return nearest_action(wanted, centres)


EXPERT = LawSpec(guided_expert, (keys.POSITIONS, keys.VELOCITIES, keys.GOAL, keys.ADJACENCY), params=GAINS)


# ----- the environment ------------------------------------------------------------------
class GuidedNavigationEnv(SwarmEnv):
    """``K`` agents must all come within ``eps`` of a goal that ``informed`` of them know
    (module docstring); ``t_GN`` is the step at which that first holds.

    Observation of agent ``i`` (``2P`` values): the number of visible neighbours in each of
    its ``P`` bins, then the one-hot bin of the goal (zeros for an uninformed agent).

    Keyword Args:
        informed: ``L``, the agents that know the goal (default 2), in ``[1, K]``.
        eps: arrival radius around the goal (default 0.5).
        goal_distance: the goal's distance from the start's centroid, in start radii
            (:meth:`SwarmEnv.disc_radius_for`; default 2.0, one radius beyond the disc).
        start, patch_of: the start's family and patch size, as in
            :class:`~swarm_rl.tasks.RendezvousEnv` (default the disc).
        **kwargs: see :class:`~swarm_rl.envs._base.SwarmEnv`.
    """

    task = "guided_navigation"
    min_agents = 1

    def __init__(self, *, num_agents: int, informed: int = 2, eps: float = 0.5, goal_distance: float = 2.0,
                 start: str = "disc", patch_of: int = 0, **kwargs):
        if isinstance(informed, bool) or not (isinstance(informed, int) and isinstance(num_agents, int)
                                               and 1 <= informed <= num_agents):
            raise ValueError(f"informed must be an integer in [1, num_agents = {num_agents}], got {informed!r}")
        self.informed = informed
        self.eps = positive("eps", eps)
        self.goal_distance = non_negative("goal_distance", goal_distance)
        self.start = check_start(start)
        self.patch_of = check_patch_of(patch_of, num_agents)
        super().__init__(num_agents=num_agents, **kwargs)
        self._expert_law = EXPERT.bind(self.geometry, self.gains)

    def _state_specs(self) -> dict:
        k = self.num_agents
        return {**super()._state_specs(), "goal": Unbounded(shape=(2,), dtype=torch.float32),
                "informed": Binary(n=k, shape=(k,), dtype=torch.bool)}

    def _observation_dim(self) -> int:
        return 2 * self.num_bins

    def _extra_specs(self) -> dict:
        return {keys.NUM_ARRIVED: Unbounded(shape=(1,), dtype=torch.int64)}

    def _sample_states(self, n: int) -> TensorDict:
        k, device = self.num_agents, self.rng.device
        positions = sample_swarm(self.start, n, k, patch_of=self.patch_of, radius_for=self.disc_radius_for,
                                 d_lim=self.d_lim, generator=self.rng, device=device)
        angle = 2 * math.pi * torch.rand(n, 1, generator=self.rng, device=device)
        reach = self.goal_distance * self.swarm_radius
        goal = positions.mean(-2) + reach * torch.cat([angle.cos(), angle.sin()], dim=-1)  # [n, 2]
        rank = torch.rand(n, k, generator=self.rng, device=device).argsort(-1)
        informed = rank < self.informed  # [n, K], L agents per swarm
        return TensorDict({"positions": positions, "velocities": torch.zeros_like(positions), "goal": goal,
                           "informed": informed}, batch_size=[n], device=self.device)

    def _acceptable(self, state, obs) -> torch.Tensor:
        return self._connected(obs) & ~obs["goal"]

    def _features(self, state: TensorDict, agents, failed: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        positions, goal = state["positions"], state["goal"]
        offset = goal.unsqueeze(-2) - positions  # [n, K, 2]
        goal_bin = radial_bins(offset, r_in=self.r_in, num_sectors=self.num_sectors)  # [n, K]
        sees_goal = torch.nn.functional.one_hot(goal_bin, self.num_bins).to(torch.float32)
        sees_goal = sees_goal * state["informed"].unsqueeze(-1)  # [n, K, P]
        arrived = squared_norm(offset) <= self.eps * self.eps  # [n, K]
        return {
            "observation": torch.cat([agents.counts, sees_goal], dim=-1),
            keys.NUM_ARRIVED: arrived.sum(-1, keepdim=True),
            "goal": arrived.all(-1),
        }

    def _expert_entries(self, state: TensorDict, failed, previous, graph: torch.Tensor) -> dict:
        label = self._expert_law(state["positions"], state["velocities"], state["goal"], graph, self.action_centres)
        return {keys.EXPERT_ACTION: label}


# ----- drawing and the task record --------------------------------------------------------
def overlay(ax, frame, env) -> str:
    """The goal as a star with its arrival circle; informed agents in orange."""
    goal = frame[keys.GOAL][0].cpu().numpy()
    s = frame[keys.POSITIONS][0].cpu().numpy()
    informed = frame[keys.INFORMED][0].cpu().numpy()
    from matplotlib.patches import Circle

    ax.add_patch(Circle(goal, env.eps, fill=False, ls="--", color="tab:green"))
    ax.scatter([goal[0]], [goal[1]], marker="*", s=120, c="tab:green", zorder=4, label="goal")
    ax.scatter(s[informed, 0], s[informed, 1], s=24, c="tab:orange", zorder=5, label="informed")
    arrived = ((s - goal) ** 2).sum(-1) <= env.eps ** 2
    return f"arrived {int(arrived.sum())}/{len(s)}"


TASK = Task(
    name="guided_navigation",
    env=GuidedNavigationEnv,
    expert=EXPERT,
    baselines={
        "local": LawSpec(local_law, (keys.POSITIONS, keys.ADJACENCY, keys.GOAL, keys.INFORMED)),
        "flocking": LawSpec(flocking_law, (keys.POSITIONS, keys.VELOCITIES, keys.ADJACENCY, keys.GOAL, keys.INFORMED)),
    },
    observation_blocks=("agents", "goal"),
    time_name="t_GN",
    agents=(10, 20, 50, 100),
    starts=True,
    critic_points=("positions", "goal"),
    swarm_state=("goal",),
    landmarks=(keys.GOAL,),
    overlay=overlay,
    config=CONFIG_DIR / "guided_navigation.yaml",
    finetune_config=CONFIG_DIR / "finetune_guided_navigation.yaml",
    summary="K agents reach a goal that only L of them know (default 2); expert: all head for it, no link breaks",
)
