"""``swarm-rl reproduce``: the paper's section 6 evaluation as figures, tables and a report.

Each section is a module with ``NAME``, ``TITLE``, ``run(out_dir, settings) -> data`` (writes
its figures under ``DIR/<NAME>/``; the data become ``DIR/<NAME>/<NAME>.json``),
``markdown(data)`` and ``claims(data)`` (rows of the claims table, verdicts computed from the
data). ``report.md`` is assembled from whichever sections' files exist, so a section can be
re-run alone and the report regenerated. A new section is one module plus one entry in
``SECTIONS``.
"""

from swarm_rl.reproduce import (
    animations,
    assignment,
    comm_analysis,
    comm_sweep,
    controller,
    guided_navigation,
    performance,
    robustness,
    snapshots,
)
from swarm_rl.reproduce.common import Settings
from swarm_rl.reproduce.runner import reproduce

SECTIONS = {m.NAME: m for m in (performance, snapshots, comm_sweep, comm_analysis, assignment, guided_navigation,
                                 animations, robustness, controller)}

__all__ = ["SECTIONS", "Settings", "reproduce"]
