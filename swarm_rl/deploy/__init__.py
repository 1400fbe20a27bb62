"""What a robot runs around a learned policy: the connectivity shield (a certificate that
no visibility link of the start breaks) and the guard (an opt-in fallback that runs a task's guard
law, replacing an action the agent's own view proves wrong). ``evaluate``, ``render``, the
PettingZoo example and the exported robot program all use these."""

from swarm_rl.deploy.guard import Guard, hold_action
from swarm_rl.deploy.shield import AgentShield, ConnectivityShield

__all__ = ["AgentShield", "ConnectivityShield", "Guard", "hold_action"]
