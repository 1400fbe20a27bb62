"""Training objectives."""

from swarm_rl.objectives.imitation import ImitationLoss
from swarm_rl.objectives.ppo import FinetuneLoss

__all__ = ["ImitationLoss", "FinetuneLoss"]
