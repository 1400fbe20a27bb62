"""The learned distributed policy: routing, network, TensorDict wrappers, MSMANN unroll;
and the centralized critic of PPO fine-tuning."""

from swarm_rl.modules.channel import MessageChannel
from swarm_rl.modules.critic import CentralizedCritic, make_critic
from swarm_rl.modules.policy import (
    DistributedPolicyNet,
    MessagePassingModule,
    make_actor,
    make_primer,
)
from swarm_rl.modules.routing import route
from swarm_rl.modules.unroll import UnrollModule, unroll

__all__ = ["route", "MessageChannel", "DistributedPolicyNet", "MessagePassingModule", "make_actor", "make_primer",
           "unroll", "UnrollModule", "CentralizedCritic", "make_critic"]
