"""Bridges to other simulators and APIs (optional extras): ``swarm_rl.interop.vmas`` needs
``pip install swarm-rl[vmas]``, ``swarm_rl.interop.pettingzoo`` ``pip install swarm-rl[pettingzoo]``."""
