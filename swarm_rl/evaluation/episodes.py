"""Run a batch of episodes to their goal and record what happened."""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

from swarm_rl import keys


@dataclass
class Episodes:
    """Outcome of ``B`` episodes run side by side from one reset.

    Attributes:
        times: [B] float, the first step at which the goal held (``t_RV`` or ``t_PA``);
            NaN for an episode that never reached it within the horizon.
        frames: one TensorDict of the global state (and metrics) per step, step 0 first;
            empty unless recording was asked for.
        goal: [T, B] bool, whether the goal held after each step (row 0: the reset), and
        centroids: [T, B, 2], the swarms' mean positions; ``None`` unless a hold window
            was asked for (:func:`swarm_rl.evaluation.hold.hold_outcome` reads them).
        changed: wrapper name (``"shield"``, ``"guard"``) -> [B] the agent-steps, up to
            each swarm's goal time, in which that wrapper replaced the action it was handed
            (only the wrappers the policy has); ``agent_steps`` [B] counts them all.
        lost_links: [B] the visibility links of the start (pairs within ``d_lim``) that
            were longer than ``d_lim`` at some evaluated step, hold window included.
    """

    times: torch.Tensor
    frames: list[TensorDict] = field(default_factory=list)
    goal: torch.Tensor | None = None
    centroids: torch.Tensor | None = None
    changed: dict[str, torch.Tensor] = field(default_factory=dict)
    agent_steps: torch.Tensor | None = None
    lost_links: torch.Tensor | None = None

    @property
    def success(self) -> torch.Tensor:
        return ~self.times.isnan()


def _frame(td: TensorDict) -> TensorDict:
    metrics = [key for key in td.keys() if key not in (keys.AGENTS, "next")]  # the state and the task's metrics
    return td.select(*metrics, keys.ADJACENCY, strict=False).clone()


@torch.no_grad()
def run_episodes(
    env, policy, *, max_steps: int | None = None, record: bool = False, deterministic: bool = True,
    hold_steps: int = 0,
) -> Episodes:
    """Reset ``env`` once and step all its swarms with ``policy`` until every one reached
    its goal or ``max_steps`` (default: the env's horizon) ran out. Episodes that are done
    keep being simulated (their time is already recorded); no automatic reset happens.
    Stochastic policies take their most likely action unless ``deterministic=False``.

    With ``hold_steps > 0`` every episode that reached its goal is simulated ``hold_steps``
    steps further (past ``max_steps`` if need be: the env's truncation flag stops nothing
    here), and the goal flags and centroids of every step are kept. Goal times still count
    only up to ``max_steps``, so they are those of ``hold_steps = 0``.
    """
    if not isinstance(hold_steps, int) or hold_steps < 0:
        raise ValueError(f"hold_steps must be an integer >= 0, got {hold_steps!r}")
    exploration = ExplorationType.DETERMINISTIC if deterministic else ExplorationType.RANDOM
    with set_exploration_type(exploration):
        return _run(env, policy, max_steps=env.horizon if max_steps is None else max_steps, record=record,
                    hold_steps=hold_steps)


def _run(env, policy, *, max_steps: int, record: bool, hold_steps: int) -> Episodes:
    td = env.reset()
    b = env.batch_size[0]
    times = torch.full((b,), torch.nan, device="cpu")  # kept on the CPU, as are goal, centroids
    frames = [_frame(td)] if record else []
    goal, centroids = [], []  # per step, kept only for a hold window
    if hold_steps:
        goal.append(td.get(keys.TERMINATED).reshape(-1).cpu())
        centroids.append(td.get(keys.POSITIONS).mean(-2).cpu())
    links = _start_links(td.get(keys.POSITIONS), env.d_lim)
    lost = torch.zeros(len(links[0]), dtype=torch.bool, device=links[0].device)
    changed, agent_steps = {}, torch.zeros(b, dtype=torch.long, device="cpu")
    for t in range(1, max_steps + hold_steps + 1):
        td = policy(td)
        if t <= max_steps:  # the agent-steps up to each swarm's goal
            counting = times.isnan()
            agent_steps += counting.long() * env.num_agents
            for name, key in keys.WRAPPER_CHANGES.items():
                flag = td.get(key, None)
                if flag is not None:
                    steps = flag.reshape(b, -1).sum(-1).cpu() * counting
                    changed[name] = changed.get(name, torch.zeros(b, dtype=torch.long, device="cpu")) + steps
        td = env.step(td)
        lost |= _broken(td.get(("next", *keys.POSITIONS)), links, env.d_lim)
        terminated = td.get(("next", keys.TERMINATED)).reshape(-1).cpu()
        if t <= max_steps:
            times[terminated & times.isnan()] = float(t)
        if hold_steps:
            goal.append(terminated)
            centroids.append(td.get(("next", *keys.POSITIONS)).mean(-2).cpu())
        td = step_mdp(td, keep_other=True)
        if record:
            frames.append(_frame(td))
        waiting = (times.isnan() & (t < max_steps)) | (times + hold_steps > t)  # [B]
        if not waiting.any():
            break
    swarm = links[0].cpu().div(env.num_agents, rounding_mode="floor")
    lost_links = torch.zeros(b, dtype=torch.long, device="cpu").index_add_(0, swarm, lost.long().cpu())
    out = Episodes(times=times, frames=frames, changed=changed, agent_steps=agent_steps, lost_links=lost_links)
    if hold_steps:
        out.goal, out.centroids = torch.stack(goal), torch.stack(centroids)
    return out


def _start_links(positions: torch.Tensor, d_lim: float) -> tuple[torch.Tensor, torch.Tensor]:
    """The visibility links of the start as flat (swarm, agent) index pairs, each once (a
    cell list for large swarms: O(K * degree))."""
    from swarm_rl.core.cells import radius_pairs

    pairs = radius_pairs(positions, radius=d_lim)
    keep = pairs.row < pairs.col
    return pairs.row[keep], pairs.col[keep]


def _broken(positions: torch.Tensor, links, d_lim: float) -> torch.Tensor:
    """[E] bool: which start links are longer than ``d_lim`` now."""
    flat = positions.reshape(-1, 2)
    gap = flat[links[0]] - flat[links[1]]
    return gap[:, 0].square() + gap[:, 1].square() > d_lim * d_lim
