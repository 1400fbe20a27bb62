"""Bridges to other simulators (optional extras): ``swarm_rl.interop.vmas`` needs ``pip install swarm-rl[vmas]``."""
