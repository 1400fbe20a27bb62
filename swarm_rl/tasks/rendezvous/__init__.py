"""Rendezvous (paper section 5.1), in one home: the env, the SEC expert and the distributed
laws, the guard law and the task record."""

from swarm_rl.tasks.rendezvous.env import RendezvousEnv
from swarm_rl.tasks.rendezvous.guard import rendezvous_guard
from swarm_rl.tasks.rendezvous.laws import EXPERT, averaging_law, circumcenter_law, rendezvous_expert
from swarm_rl.tasks.rendezvous.record import TASK

__all__ = ["RendezvousEnv", "TASK", "EXPERT", "rendezvous_expert", "circumcenter_law", "averaging_law",
           "rendezvous_guard"]
