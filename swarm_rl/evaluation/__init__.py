"""Evaluation: batched episodes, paired comparisons across K, hold windows, results files and plots."""

from swarm_rl.evaluation.episodes import Episodes, run_episodes
from swarm_rl.evaluation.evaluate import COLUMNS, evaluate, format_table, summarize, write_results
from swarm_rl.evaluation.hold import Hold, hold_outcome, summarize_hold

__all__ = ["Episodes", "run_episodes", "evaluate", "summarize", "write_results", "format_table", "COLUMNS",
           "Hold", "hold_outcome", "summarize_hold"]
