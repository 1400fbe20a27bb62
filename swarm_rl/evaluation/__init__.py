"""Evaluation: batched episodes, paired comparisons across K, results files and plots."""

from swarm_rl.evaluation.episodes import Episodes, run_episodes
from swarm_rl.evaluation.evaluate import COLUMNS, evaluate, format_table, summarize, write_results

__all__ = ["Episodes", "run_episodes", "evaluate", "summarize", "write_results", "format_table", "COLUMNS"]
