"""Training objectives."""

from swarm_rl.objectives.imitation import ImitationLoss

__all__ = ["ImitationLoss"]
