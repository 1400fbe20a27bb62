"""Sweeps: many ``swarm-rl train`` runs from one sweep config, on one machine or a Ray cluster.

``spec`` parses and expands a sweep config into runs, ``run`` executes one run (skip,
resume or start; its completion marker), ``local`` and ``ray_backend`` execute many,
``driver`` ties them together and writes ``summary.csv``.
"""

from swarm_rl.sweep.driver import BACKENDS, run_sweep
from swarm_rl.sweep.spec import Run, Sweep, expand, load_sweep, parse_sweep

__all__ = ["BACKENDS", "Run", "Sweep", "expand", "load_sweep", "parse_sweep", "run_sweep"]
