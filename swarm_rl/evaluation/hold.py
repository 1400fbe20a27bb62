"""Whether a swarm that reached its goal stays there: pure maths over recorded steps.

The goal time ``t`` (``t_RV``, ``t_PA``) keeps the paper's definition, the first step at
which the goal holds. A converged trial *held* when, over the ``hold_steps`` steps after
``t``, the goal held at every step and the swarm's centroid stayed within ``drift_limit``
of where it was at ``t``: a swarm that meets must stay met, and must not drive away
together. Trials that never reached the goal are left out.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch


class Hold(NamedTuple):
    """Outcome of the hold window of ``B`` trials (see :func:`hold_outcome`)."""

    held: torch.Tensor  # [B] bool, False where the goal was never reached
    met: torch.Tensor  # [B] bool, the goal alone held all along (whatever the drift); False likewise
    drift: torch.Tensor  # [B] float, largest centroid displacement in the window; NaN if never reached


def hold_outcome(
    goal: torch.Tensor, centroids: torch.Tensor, times: torch.Tensor, *, hold_steps: int, drift_limit: float
) -> Hold:
    """The hold window of every trial: steps ``times[b] .. times[b] + hold_steps``.

    goal [T, B] bool, whether the goal holds in the state after step ``s`` (row 0: the
    reset state); centroids [T, B, 2] of those states; times [B] float, the first step at
    which the goal held (NaN: never). The recording must cover every converged trial's
    window: ``T > times[b] + hold_steps``.
    -> :class:`Hold`
    """
    if not isinstance(hold_steps, int) or hold_steps < 1:
        raise ValueError(f"hold_steps must be an integer >= 1, got {hold_steps!r}")
    if not (isinstance(drift_limit, (int, float)) and drift_limit >= 0):
        raise ValueError(f"drift_limit must be a number >= 0, got {drift_limit!r}")
    num_steps, b = goal.shape
    converged = ~times.isnan()  # [B]
    start = torch.where(converged, times, 0.0).long()  # [B]
    window = start + torch.arange(hold_steps + 1, device=times.device).unsqueeze(-1)  # [W, B] step indices
    if converged.any() and window[-1][converged].max() >= num_steps:
        raise ValueError(f"the recording ({num_steps} states) ends before the hold window "
                         f"of a trial that reached its goal at step {int(start[converged].max())}")
    window = window.clamp(max=num_steps - 1)
    trial = torch.arange(b, device=times.device)
    stayed = goal[window, trial].all(0)  # [W, B] -> [B]
    offset = centroids[window, trial] - centroids[start, trial]  # [W, B, 2]
    drift = offset.norm(dim=-1).amax(0)  # [B]
    met = converged & stayed
    return Hold(held=met & (drift <= drift_limit), met=met, drift=torch.where(converged, drift, torch.nan))


def summarize_hold(hold: Hold | None) -> dict[str, float]:
    """``hold_rate`` (percent of the converged trials that held), ``met_rate`` (percent
    whose goal alone held all along, whatever their drift), ``median_drift`` and
    ``max_drift`` (their centroid drift over the window); NaN without a hold window or
    without a converged trial."""
    if hold is None or hold.drift.isnan().all():
        return {"hold_rate": math.nan, "met_rate": math.nan, "median_drift": math.nan, "max_drift": math.nan}
    converged = ~hold.drift.isnan()
    drift = hold.drift[converged].double()
    return {
        "hold_rate": 100.0 * hold.held[converged].double().mean().item(),
        "met_rate": 100.0 * hold.met[converged].double().mean().item(),
        "median_drift": drift.median().item(),
        "max_drift": drift.max().item(),
    }
