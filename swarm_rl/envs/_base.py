"""Shared machinery of the swarm environments: specs, batched reset, seeding, failures.

A task subclasses :class:`SwarmEnv` and provides the task-specific pieces
(:mod:`~swarm_rl.envs.hooks`): how to sample a state, which states are acceptable starts,
the control force, the observation, the goal and the expert; the output is assembled in
:mod:`~swarm_rl.envs.output` and the graph layout kept in :mod:`~swarm_rl.envs.layout`. The physics state (positions, velocities, targets, step counts) lives on
``self`` as one batched TensorDict that every reset updates only where ``"_reset"`` is set;
it is also emitted under ``"state"`` for the expert and for centralized critics. The last
output is kept too, so that a partial reset observes (and labels) only the rows it resets.

Agent failures (:class:`~swarm_rl.transforms.AgentFailure`) reach the env as
``("agents", "failure_step")`` in the step input: from that step on an agent stops (zero
velocity, fixed position) and tasks that support failures leave it out of the goal and of
the expert's plan.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs import EnvBase

from swarm_rl import keys
from swarm_rl.envs import checks
from swarm_rl.envs.hooks import TaskHooks
from swarm_rl.envs.layout import GraphLayout
from swarm_rl.envs.output import Emission
from swarm_rl.envs.specs import make_specs
from swarm_rl.envs.starts import JOIN_AFTER
from swarm_rl.core.dynamics import clip_norm, double_integrator
from swarm_rl.core.records import BinGeometry, Gains

NEIGHBOUR_LAYOUTS = ("dense", "sparse", "auto")
AUTO_SPARSE_FROM = 200  # "auto": the sparse layout from this many agents on (benchmarks/env_throughput.py)


class SwarmEnv(TaskHooks, Emission, GraphLayout, EnvBase):
    """Batched swarm of ``K`` double-integrator agents steered by discrete waypoints.

    Keyword Args:
        num_agents: ``K``.
        batch_size: ``[B]``, the number of independent swarms simulated together.
        d_lim: visibility radius.
        r_in: radius of the inner bin (the "hold" action), in ``(0, d_lim)``.
        num_sectors: ring sectors; ``P = 1 + num_sectors`` bins and actions.
            The three are kept as one record, :attr:`geometry` (:class:`~swarm_rl.core.records.BinGeometry`).
        dt: integration step.
        kp, kd: PD gains of the waypoint controller.
        u_max: force limit (norm of the control). ``dt``, ``kp``, ``kd``, ``u_max`` are kept
            as :attr:`gains` (:class:`~swarm_rl.core.records.Gains`).
        disc_radius: initial swarm radius at ``K = 10``; it grows as ``sqrt(K / 10)`` so the
            density is the same for every ``K``.
        horizon: steps after which an episode is truncated.
        step_penalty: reward ``-step_penalty`` for every step after which the goal does
            not hold (default 1; the tasks add their own terms, :mod:`swarm_rl.envs.rewards`).
        expert_labels: emit the centralized expert's action at every step.
        observe: further blocks of every agent's observation, after the task's own, from
            :data:`swarm_rl.core.blocks.BLOCKS`: ``"agent_ranges"`` (how far the farthest
            neighbour in each bin is) and ``"previous_action"`` (the agent's last action,
            one-hot), or from the task's own :attr:`task_blocks`; the order given is the
            order in the observation.
        shield_labels: filter those labels through the connectivity shield
            (:func:`~swarm_rl.core.links.link_keeping_actions`): a label that could break
            a visibility link becomes the allowed action nearest it, so a policy that
            imitates them learns to keep the swarm's links itself.
        max_resample: rounds of rejection sampling before a reset gives up.
        neighbours: how the graph is computed and emitted. ``"dense"``: ``adjacency`` and
            ``neighbour_bins`` as ``[K, K]`` tensors (``K^2`` time and memory);
            ``"sparse"``: a cell list (``O(K * degree)``) and neighbour lists,
            ``("agents", "neighbours")`` and ``neighbour_bins`` of shape ``[K, D]`` with ``D``
            the batch's largest degree, no ``adjacency`` (:mod:`swarm_rl.core.neighbours`);
            ``"auto"`` (default): sparse from ``K = AUTO_SPARSE_FROM`` on. Both give the same
            observations, goals, labels and (through :func:`~swarm_rl.modules.route`) messages.
        goal_hold: ``0`` (default) terminates an episode at the first step at which its goal
            holds (the paper's ``t_RV``, ``t_PA``); ``H > 0`` only once the goal has held for
            ``H`` further consecutive steps (a swarm that meets and breaks apart starts
            over), so that training sees, and the expert labels, swarms that must stay met.
            The count is emitted as ``goal_steps``.
        device: torch device of every tensor the env emits and keeps.
        seed: seed of the environment's ``torch.Generator`` (random if ``None``). The
            generator is a CPU one on every device: initial states are drawn (and
            resampled) on the CPU and then moved, so a seed gives the same starts on a GPU.
    """

    batch_locked = True
    _supports_set_state = True
    min_agents = 1
    supports_failures = False  # the task defines its goal without the failed agents

    def __init__(
        self,
        *,
        num_agents: int,
        batch_size: int | Sequence[int] | torch.Size = (1,),
        d_lim: float = 1.0,
        r_in: float = 0.2,
        num_sectors: int = 8,
        dt: float = 0.1,
        kp: float = 4.0,
        kd: float = 3.0,
        u_max: float = 3.0,
        disc_radius: float = 1.0,
        horizon: int = 500,
        step_penalty: float = 1.0,
        expert_labels: bool = True,
        shield_labels: bool = False,
        observe: Sequence[str] = (),
        max_resample: int = 1000,
        goal_hold: int = 0,
        neighbours: str = "auto",
        device: torch.device | str | None = None,
        seed: int | None = None,
    ):
        if not isinstance(num_agents, int) or num_agents < self.min_agents:
            raise ValueError(f"num_agents must be an integer >= {self.min_agents}, got {num_agents!r}")
        self.geometry = BinGeometry(d_lim=d_lim, r_in=r_in, num_sectors=num_sectors)
        self.gains = Gains(kp=kp, kd=kd, u_max=u_max, dt=dt)
        if not isinstance(horizon, int) or horizon < 1:
            raise ValueError(f"horizon must be an integer >= 1, got {horizon!r}")
        if not isinstance(max_resample, int) or max_resample < 1:
            raise ValueError(f"max_resample must be an integer >= 1, got {max_resample!r}")
        if not isinstance(goal_hold, int) or goal_hold < 0:
            raise ValueError(f"goal_hold must be an integer >= 0, got {goal_hold!r}")
        self.goal_hold = goal_hold
        if neighbours not in NEIGHBOUR_LAYOUTS:
            raise ValueError(f"neighbours must be one of {', '.join(NEIGHBOUR_LAYOUTS)}, got {neighbours!r}")
        self.sparse = neighbours == "sparse" or (neighbours == "auto" and num_agents >= AUTO_SPARSE_FROM)
        self.step_penalty = checks.non_negative("step_penalty", step_penalty)
        super().__init__(device=device or "cpu", batch_size=checks.batch_size(batch_size))
        self.num_agents = num_agents
        self.disc_radius = checks.positive("disc_radius", disc_radius)
        self.horizon = horizon
        self.expert_labels = bool(expert_labels)
        if not isinstance(shield_labels, bool):
            raise ValueError(f"shield_labels must be true or false, got {shield_labels!r}")
        self.shield_labels = shield_labels
        self.observe = checks.observation_blocks(observe, tuple(self.task_blocks))
        self.max_resample = max_resample
        self.action_centres = self.geometry.action_centres(self.device)
        make_specs(self)
        self._physics: TensorDict | None = None
        self._last: TensorDict | None = None  # the last output, reused by partial resets
        self._pending: tuple[torch.Tensor, TensorDict, int] | None = None  # sparse: starts drawn at a step
        self.rng: torch.Generator | None = None
        if seed is None:
            seed = int(torch.empty((), dtype=torch.int64, device="cpu").random_().item())
        self.set_seed(seed)

    # ----- the records, field by field (read-only) -----------------------------------
    d_lim = property(lambda self: self.geometry.d_lim, doc="visibility radius (:attr:`geometry`)")
    r_in = property(lambda self: self.geometry.r_in, doc="inner-bin radius (:attr:`geometry`)")
    num_sectors = property(lambda self: self.geometry.num_sectors, doc="ring sectors (:attr:`geometry`)")
    num_bins = property(lambda self: self.geometry.num_bins, doc="``P``, bins and actions (:attr:`geometry`)")
    kp = property(lambda self: self.gains.kp, doc="PD gain on the waypoint (:attr:`gains`)")
    kd = property(lambda self: self.gains.kd, doc="PD gain on the velocity (:attr:`gains`)")
    u_max = property(lambda self: self.gains.u_max, doc="force limit (:attr:`gains`)")
    dt = property(lambda self: self.gains.dt, doc="integration step (:attr:`gains`)")

    # ----- seeding and sampling ----------------------------------------------------
    def _set_seed(self, seed: int | None) -> None:
        self.rng = torch.Generator(device="cpu")  # the same starts on every device
        self.rng.manual_seed(int(seed) if seed is not None else torch.seed())

    def _sample_valid(self, n: int) -> TensorDict:
        """Rejection-sample ``n`` acceptable initial states."""
        accepted = self._sample_states(n)
        pending = torch.ones(n, dtype=torch.bool, device=self.device)
        for round_ in range(self.max_resample):
            idx = pending.nonzero().squeeze(-1)
            candidates = self._sample_states(len(idx))
            if round_ >= JOIN_AFTER:  # large swarms: rejection alone rarely connects them
                candidates = self._joined(candidates)
            ok = self._acceptable(candidates, self._observe(candidates))
            accepted[idx[ok]] = candidates[ok]
            pending[idx[ok]] = False
            if not pending.any():
                return accepted
        raise RuntimeError(
            f"no acceptable initial state after max_resample={self.max_resample} rounds; "
            "increase disc_radius's density (a smaller disc_radius) or max_resample"
        )

    # ----- EnvBase API -------------------------------------------------------------
    def _reset(self, tensordict: TensorDictBase | None, **kwargs) -> TensorDictBase:
        b = self.batch_size[0]
        reset = None if tensordict is None else tensordict.get(keys.RESET, None)
        reset = (
            torch.ones(b, dtype=torch.bool, device=self.device)
            if reset is None or self._physics is None
            else reset.reshape(b).to(self.device)
        )
        rows = reset.nonzero().squeeze(-1)
        pending, self._pending = self._pending, None
        if kwargs.get("set_state") and tensordict is not None and keys.POSITIONS in tensordict.keys(True):
            fresh = checks.given_states(tensordict, rows, self._state_specs(), batch_size=self.batch_size,
                                       device=self.device)
        elif pending is not None and torch.equal(pending[0], rows):
            fresh = pending[1].clone()  # drawn when these episodes ended (see _draw_next_starts)
        else:
            fresh = self._sample_valid(len(rows))
        fresh["step_count"] = torch.zeros(len(rows), 1, dtype=torch.int64, device=self.device)
        if "previous_action" in self.observe:  # at rest: as if it had held
            fresh["previous_action"] = torch.zeros(len(rows), self.num_agents, dtype=torch.int64, device=self.device)
        failure_step = self._failures(tensordict)
        fresh_out = self._output(fresh, None if failure_step is None else failure_step[rows] <= 0)
        for name in ("done", "terminated", "truncated"):  # an episode never starts done
            fresh_out[name] = torch.zeros_like(fresh_out[name])
        if self._last is None or len(rows) == self.batch_size[0]:
            self._physics, out = fresh, fresh_out
        else:  # only the reset rows are observed (and labelled) again
            physics, out = self._physics.clone(), self._last.clone()
            if self.sparse:  # one list width for the kept and the fresh rows
                out, fresh_out = self._widened(out, fresh_out)
            physics[rows], out[rows] = fresh, fresh_out
            self._physics = physics
        self._last = out
        return out.exclude(keys.REWARD)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = checks.checked_action(
            tensordict.get(keys.ACTION, None), shape=(*self.batch_size, self.num_agents), num_bins=self.num_bins
        )
        failure_step = self._failures(tensordict)
        state = self._physics
        offsets = self.action_centres[action]  # [B, K, 2]
        force = clip_norm(self._control(state, offsets), self.u_max)
        positions, velocities = double_integrator(
            state["positions"], state["velocities"], force, dt=self.dt
        )
        step_count = state["step_count"] + 1
        failed = None
        if failure_step is not None:  # failed agents stop where they are
            frozen = (state["step_count"] >= failure_step).unsqueeze(-1)  # [B, K, 1]
            positions = torch.where(frozen, state["positions"], positions)
            velocities = torch.where(frozen, 0.0, velocities)
            failed = step_count >= failure_step  # [B, K] as of the new state
        physics = state.copy()  # shallow: the previous step's output keeps its tensors
        physics.update({"positions": positions, "velocities": velocities, "step_count": step_count})
        if "previous_action" in self.observe:
            physics["previous_action"] = action
        self._physics = physics
        out = self._output(physics, failed, previous=self._last)
        self._last = self._draw_next_starts(out) if self.sparse else out
        return self._last.copy()  # transforms may rewrite what they get: the cache keeps the env's own

    def _failures(self, tensordict: TensorDictBase | None) -> torch.Tensor | None:
        """The failure steps [B, K] handed in with a reset or a step, if any."""
        if tensordict is None:
            return None
        failure_step = checks.checked_failures(
            tensordict.get(keys.FAILURE_STEP, None), shape=(*self.batch_size, self.num_agents),
            supported=self.supports_failures, task=self.task,
        )
        return None if failure_step is None else failure_step.to(self.device)
