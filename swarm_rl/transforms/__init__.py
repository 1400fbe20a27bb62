"""Composable TorchRL transforms: the neighbour graph and bins, expert labels, faults.

They work on any multi-agent env that emits per-agent positions (the key is an argument):
the package's environments compute the same quantities with the same functions.
``WaypointController`` lets the package's discrete policies drive force-controlled envs;
``PreviousAction`` keeps their last action for the ``previous_action`` observation block.
"""

from swarm_rl.transforms.control import PreviousAction, WaypointController
from swarm_rl.transforms.faults import AgentFailure, Faults
from swarm_rl.transforms.graph import NeighbourGraph
from swarm_rl.transforms.labels import ExpertLabels

__all__ = ["NeighbourGraph", "ExpertLabels", "WaypointController", "PreviousAction", "AgentFailure", "Faults"]
