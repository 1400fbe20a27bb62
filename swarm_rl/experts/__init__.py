"""What the distributed laws see (:mod:`swarm_rl.experts.laws`) and a law as a policy
(:class:`LawPolicy`); the tasks' laws themselves live in their homes under ``swarm_rl.tasks``."""

from swarm_rl.experts.laws import local_view, seen_values
from swarm_rl.experts.policies import LawPolicy

__all__ = ["local_view", "seen_values", "LawPolicy"]
