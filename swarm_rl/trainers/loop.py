"""The small pieces of a training loop: the learned policy's name in evaluations, the
logger, metric names, memory, the progress bar's fields (:class:`~swarm_rl.trainers.run.Run`
puts them together)."""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from pathlib import Path

import torch

from swarm_rl.evaluation.policies import resolve_policy


@dataclass(frozen=True)
class PolicyByName:
    """``make_policy`` of a run's evaluations: builds the policy a name in ``eval.baselines``
    or a final-table row stands for, ``"learned"`` being the run's ``net`` (most likely action)
    and any other name a law or a checkpoint (an object, so that it pickles for
    ``evaluate``'s workers)."""

    net: torch.nn.Module

    def __call__(self, name, env, *, channel=None):
        from swarm_rl.modules.policy import make_actor

        learned = {"learned": lambda env, channel: make_actor(self.net, channel=channel)}
        return resolve_policy(name, env, channel=channel, named=learned)


def make_logger(backend: str, out_dir: Path):
    """torchrl's CSV (``"csv"``) or TensorBoard logger, or ``None`` (``"none"``)."""
    if backend == "none":
        return None
    if backend == "tensorboard":
        from torchrl.record.loggers.tensorboard import TensorboardLogger

        return TensorboardLogger(exp_name="train", log_dir=str(out_dir))
    from torchrl.record.loggers.csv import CSVLogger

    return CSVLogger(exp_name="train", log_dir=str(out_dir))


def log_metrics(logger, metrics: dict, step: int) -> None:
    if logger is not None:
        for name, value in metrics.items():
            logger.log_scalar(name, float(value), step=step)


def eval_metrics(rows: list[dict]) -> dict:
    """``eval/convergence_rate_K10`` for the learned policy, ``eval/circumcenter/...`` for others."""
    out = {}
    for r in rows:
        prefix = "eval/" if r["policy"] == "learned" else f"eval/{r['policy']}/"
        out[f"{prefix}convergence_rate_K{r['num_agents']}"] = r["convergence_rate"]
        out[f"{prefix}mean_time_K{r['num_agents']}"] = r["mean_time"]
    return out


def resident_mib() -> float:
    """This process's resident memory now, in MiB (Linux: /proc; elsewhere the peak so far)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, AttributeError):
        import resource

        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        return peak / 2**20 if sys.platform == "darwin" else peak / 2**10


def eval_postfix(metrics: dict) -> dict:
    """Progress-bar fields of the latest evaluation (``t_K10=...``)."""
    return {f"t_{k.rsplit('_', 1)[-1]}": f"{v:.1f}" for k, v in metrics.items() if k.startswith("eval/mean_time")}
