"""Centralized experts (smallest enclosing circle, bottleneck assignment) and baselines."""

from swarm_rl.core.assignment import bottleneck_assignment
from swarm_rl.core.assignment_warm import warm_bottleneck_assignment
from swarm_rl.experts.laws import (
    assignment_expert,
    averaging_law,
    circumcenter_law,
    rendezvous_expert,
    warm_assignment_expert,
)
from swarm_rl.experts.policies import LawPolicy
from swarm_rl.core.sec import smallest_enclosing_circle

__all__ = [
    "smallest_enclosing_circle",
    "bottleneck_assignment",
    "warm_bottleneck_assignment",
    "rendezvous_expert",
    "assignment_expert",
    "warm_assignment_expert",
    "circumcenter_law",
    "averaging_law",
    "LawPolicy",
]
