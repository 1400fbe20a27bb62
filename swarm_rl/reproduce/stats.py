"""Confidence intervals of the evaluation tables: pure functions on trial outcomes.

``t_RV``/``t_PA`` use a Student-t interval over the successful trials (the paper averages
those only); the convergence rate uses the Wilson score interval, which stays inside
[0, 100] and is informative at 0% and 100%.
"""

from __future__ import annotations

import math

from scipy import stats

Z95 = 1.959963984540054


def wilson_interval(successes: int, trials: int, *, z: float = Z95) -> tuple[float, float]:
    """95% Wilson score interval of a success rate, in percent."""
    if trials < 1:
        raise ValueError(f"trials must be >= 1, got {trials}")
    p = successes / trials
    denom = 1 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    return 100.0 * min(p, max(0.0, centre - half)), 100.0 * max(p, min(1.0, centre + half))


def t_interval(mean: float, std: float, n: int, *, level: float = 0.95) -> tuple[float, float]:
    """Student-t interval of a mean from ``n`` samples; NaN bounds when ``n < 2``."""
    if n < 2 or math.isnan(mean):
        return math.nan, math.nan
    half = stats.t.ppf(0.5 + level / 2, n - 1) * std / math.sqrt(n)
    return mean - half, mean + half


def with_intervals(row: dict) -> dict:
    """An ``evaluate`` row with ``cr_lo``/``cr_hi`` (Wilson) and ``time_lo``/``time_hi`` (t)."""
    cr_lo, cr_hi = wilson_interval(row["successes"], row["trials"])
    t_lo, t_hi = t_interval(row["mean_time"], row["std_time"], row["successes"])
    return {**row, "cr_lo": cr_lo, "cr_hi": cr_hi, "time_lo": t_lo, "time_hi": t_hi}
