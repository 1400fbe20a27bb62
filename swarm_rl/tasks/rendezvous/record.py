"""Rendezvous (paper section 5.1): the SEC expert and the distributed laws of the literature."""

from __future__ import annotations

from swarm_rl import keys
from swarm_rl.core.geometry import farthest_pair
from swarm_rl.tasks.base import CONFIG_DIR, LawSpec, Task
from swarm_rl.tasks.rendezvous.env import RendezvousEnv
from swarm_rl.tasks.rendezvous.guard import rendezvous_guard
from swarm_rl.tasks.rendezvous.laws import EXPERT, averaging_law, circumcenter_law

_MEASURED = {"relative": keys.RELATIVE_POSITIONS}  # a noisy view replaces the exact offsets


def overlay(ax, frame, env) -> str:
    """The farthest pair (the diameter) in red."""
    s = frame[keys.POSITIONS][0].cpu().numpy()
    i, j = farthest_pair(frame[keys.POSITIONS][:1])[0].tolist()
    ax.plot(s[[i, j], 0], s[[i, j], 1], color="tab:red", lw=1.2)
    return f"diameter {frame[keys.DIAMETER][0].item():.2f}"


TASK = Task(
    name="rendezvous",
    env=RendezvousEnv,
    expert=EXPERT,
    baselines={
        "circumcenter": LawSpec(circumcenter_law, (keys.POSITIONS, keys.ADJACENCY), _MEASURED),
        "averaging": LawSpec(averaging_law, (keys.POSITIONS, keys.ADJACENCY), _MEASURED),
    },
    guard=LawSpec(rendezvous_guard, (keys.POSITIONS, keys.ADJACENCY), {**_MEASURED, "failed": keys.FAILED}),
    observation_blocks=("agents",),
    time_name="t_RV",
    agents=(10, 20, 50, 100),
    env_faults=frozenset({"agent_failure", "observation_noise", "visibility"}),
    starts=True,
    overlay=overlay,
    config=CONFIG_DIR / "rendezvous.yaml",
    finetune_config=CONFIG_DIR / "finetune_rendezvous.yaml",
    summary="K agents meet (swarm diameter <= eps); expert: head for the smallest enclosing circle's centre",
)
