"""What every trainer's loop shares: the logger, the end of a batch, the final evaluation.

A trainer passes two closures: ``evaluate_policies(agents, trials, policies, workers=1) -> rows``
(the learned policy is named ``"learned"``) and ``save(iteration, metrics)`` (its atomic
checkpoint).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf

from swarm_rl.evaluation import evaluate, format_table, write_results
from swarm_rl.evaluation.policies import SHIELD_PREFIX, resolve_policy
from swarm_rl.parallel import available_cpus
from swarm_rl.io import checkpoint as ckpt


@dataclass(frozen=True)
class LearnedOrNamed:
    """``make_policy`` of a run's evaluations: ``"learned"`` is ``net`` (most likely action),
    any other name a law or a checkpoint (an object, so that it pickles for ``evaluate``'s
    workers)."""

    net: torch.nn.Module

    def __call__(self, name, env, *, channel=None):
        from swarm_rl.modules.policy import make_actor

        learned = {"learned": lambda env, channel: make_actor(self.net, channel=channel)}
        return resolve_policy(name, env, channel=channel, named=learned)


def policy_evaluator(cfg: DictConfig, net) -> Callable:
    """``evaluate_policies(agents, trials, policies, workers=1) -> rows`` on the run's
    evaluation states, ``workers`` processes side by side (the rows do not depend on it)."""

    def evaluate_policies(agents, trials, policies, workers=1):
        net.eval()
        rows = evaluate(task=cfg.task, policies=policies, agents=agents, trials=trials, seed=cfg.eval.seed,
                        env_kwargs=OmegaConf.to_container(cfg.env.params), make_policy=LearnedOrNamed(net),
                        workers=workers, device=cfg.device, progress=False)
        net.train()
        return rows

    return evaluate_policies


def make_logger(cfg: DictConfig, out_dir: Path):
    """torchrl's CSV (default) or TensorBoard logger, or ``None`` (``logger.backend``)."""
    if cfg.logger.backend == "none":
        return None
    if cfg.logger.backend == "tensorboard":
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


def log_baselines(cfg: DictConfig, evaluate_policies: Callable, logger, step: int) -> None:
    """The baselines on the run's evaluation states, logged once at the start."""
    if cfg.eval.interval and cfg.eval.baselines:
        rows = evaluate_policies(list(cfg.eval.agents), cfg.eval.trials, list(cfg.eval.baselines))
        log_metrics(logger, eval_metrics(rows), step)


def resident_mib() -> float:
    """This process's resident memory now, in MiB (Linux: /proc; elsewhere the peak so far)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, AttributeError):
        import resource

        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        return peak / 2**20 if sys.platform == "darwin" else peak / 2**10


def end_of_batch(
    cfg: DictConfig,
    done: int,
    metrics: dict,
    *,
    logger,
    history: list[dict],
    evaluate_policies: Callable,
    save: Callable[[int, dict], None],
) -> None:
    """After ``done`` batches: periodic evaluation, resident memory, logging, periodic checkpoint."""
    if cfg.eval.interval and (done % cfg.eval.interval == 0 or done == cfg.train.iterations):
        metrics.update(eval_metrics(evaluate_policies(list(cfg.eval.agents), cfg.eval.trials, ["learned"])))
    metrics["system/rss_mib"] = resident_mib()
    log_metrics(logger, metrics, done)
    history.append(metrics)
    if done % cfg.logger.checkpoint_interval == 0 or done == cfg.train.iterations:
        save(done, metrics)


def eval_postfix(metrics: dict) -> dict:
    """Progress-bar fields of the latest evaluation (``t_K10=...``)."""
    return {f"t_{k.rsplit('_', 1)[-1]}": f"{v:.1f}" for k, v in metrics.items() if k.startswith("eval/mean_time")}


def final_evaluation(cfg: DictConfig, evaluate_policies: Callable, checkpoint_path: Path, out_dir: Path) -> list[dict]:
    """The final table (baselines and the learned policy) on ``eval.workers`` processes, its
    files, and ``policy.pt``. (The periodic evaluations stay in this process: too small to
    pay for starting workers.)"""
    workers = available_cpus() if cfg.eval.workers == "auto" else cfg.eval.workers
    policies = [*cfg.eval.baselines, "learned", *([f"{SHIELD_PREFIX}learned"] if cfg.eval.shield else [])]
    rows = evaluate_policies(list(cfg.eval.final_agents), cfg.eval.final_trials, policies, workers=workers)
    write_results(rows, out_dir / "eval")
    ckpt.export_policy(ckpt.load(checkpoint_path), out_dir / "policy.pt")
    print(format_table(rows))
    print(f"wrote {checkpoint_path}, {out_dir / 'policy.pt'} and {out_dir / 'eval'}")
    return rows
