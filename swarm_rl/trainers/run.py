"""The scaffold both trainers share, built once per run.

A trainer (``dagger.py``, ``finetune_ppo.py``) reads top to bottom: it starts a :class:`Run`
(derived values, the training env, a resumed checkpoint), builds its networks, loss and
optimizer, and writes its own loop over ``run.batches(...)``; the run keeps the parts that
do not depend on the algorithm: the collector, resuming, the checkpoint, logging and the
periodic and final evaluations. It reads the config's ``eval`` and ``logger`` sections and
the collector's processes; the helpers it calls take plain values.

    run = Run.start(cfg, resume=resume, expert_labels=True)
    net = ...; optimizer = ...
    collection = run.collection(policy, inflow_shape=net.inflow_shape)
    start = run.restore(net, optimizer)
    for iteration in run.batches(net, start, desc="dagger"):
        batch = collection.batch(iteration)
        ...
        run.end_of_batch(iteration + 1, metrics, save=lambda i, m: run.save(i, m, net, optimizer))
    rows = run.finish(collection)
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from tqdm.auto import tqdm

from swarm_rl.evaluation import evaluate, format_table, write_results
from swarm_rl.evaluation.policies import GUARD_PREFIX, SHIELD_PREFIX
from swarm_rl.io import checkpoint as ckpt
from swarm_rl.tasks import make_env
from swarm_rl.trainers.collect import make_collection, resolve_workers
from swarm_rl.trainers.config import observation_options, training_env_options, training_params
from swarm_rl.trainers.loop import PolicyByName, eval_metrics, log_metrics, make_logger, resident_mib


@dataclass
class Run:
    """One training run's setting (see the module docstring); build it with :meth:`start`."""

    cfg: DictConfig
    device: torch.device
    out_dir: Path
    state: dict | None  # the checkpoint resumed from, or None
    workers: int  # collection processes
    env_kwargs: dict  # what every collection worker builds its env with
    env: Any  # the training env (the collector's, or the template of its workers')
    progress: bool = True
    history: list[dict] = field(default_factory=list)
    logger: Any = None
    net: Any = None  # the network being trained ("learned" in evaluations), set by batches()
    bar: Any = None
    saved: Any = None  # the policy fields of the last checkpoint this process wrote

    @classmethod
    def start(cls, cfg: DictConfig, *, resume: bool, expert_labels: bool, progress: bool = True) -> Run:
        """Threads, device, the run folder, the checkpoint to resume (``resume``), the seed of
        the networks' initial weights, the collection workers and the training env."""
        torch.set_num_threads(cfg.train.threads)
        device = torch.device(cfg.device)  # validated by load_config
        out_dir = Path(cfg.logger.out_dir)
        state = ckpt.load(out_dir / "checkpoint.pt") if resume else None
        torch.manual_seed(cfg.seed)
        workers = resolve_workers(cfg.collector.workers, num_envs=cfg.env.num_envs,
                                  resumed=state.get("workers", 1) if state is not None else None)
        env_kwargs = {"expert_labels": expert_labels, **training_env_options(cfg), **observation_options(cfg),
                      **training_params(cfg)}
        env = make_env(cfg.task, num_agents=cfg.env.num_agents, batch_size=[cfg.env.num_envs], seed=cfg.seed,
                       device=device, **env_kwargs)
        return cls(cfg=cfg, device=device, out_dir=out_dir, state=state, workers=workers, env_kwargs=env_kwargs,
                   env=env, progress=progress)

    @property
    def checkpoint_path(self) -> Path:
        return self.out_dir / "checkpoint.pt"

    def collection(self, policy, *, inflow_shape, prefetch: bool = False, mixed=None) -> Any:
        """The run's collector (one process, ``collector.workers`` processes or Ray actors);
        ``prefetch``: its workers collect a batch ahead (:class:`~swarm_rl.trainers.collect.Collection`);
        ``mixed``: a :class:`~swarm_rl.trainers.mix.MixedEnv`'s instead of the run's env."""
        c = self.cfg.collector
        env, env_kwargs, seed = (self.env, self.env_kwargs, self.cfg.seed) if mixed is None else (
            mixed.env, mixed.env_kwargs, mixed.seed)
        return make_collection(base_env=env, env_kwargs=env_kwargs, inflow_shape=inflow_shape,
                               policy=policy, steps=c.steps_per_batch, seed=seed,
                               workers=min(self.workers, env.batch_size[0]), backend=c.backend,
                               ray_address=c.ray_address, threads=self.cfg.train.threads,
                               device=self.device, exploration=c.exploration, prefetch=prefetch)

    def restore(self, net, optimizer, modules: Mapping[str, torch.nn.Module] | None = None) -> int:
        """Load the resumed checkpoint into ``net``, ``optimizer``, ``modules`` (by checkpoint
        field) and the env's generators; the number of batches already run (0 when new)."""
        state = self.state
        if state is None:
            return 0
        ckpt.check_resumable(state, net, task=self.cfg.task, num_bins=self.env.num_bins,
                             obs_dim=self.env.observation_dim)
        net.load_state_dict(state["state_dict"])
        for name, module in (modules or {}).items():
            module.load_state_dict(state[name])
        optimizer.load_state_dict(state["optimizer"])
        ckpt.restore_rng(state, self.env)
        return state["iteration"]

    def save(self, iteration: int, metrics: dict, net, optimizer, **extra) -> None:
        """The resumable checkpoint after ``iteration`` batches (atomic): the policy file's
        fields, the optimizer, the env's generators, the workers, and the trainer's ``extra``."""
        payload = ckpt.policy_payload(task=self.cfg.task, net=net, env_params=ckpt.env_params(self.env),
                                      config=OmegaConf.to_container(self.cfg))
        payload.update(iteration=iteration, metrics=metrics, optimizer=optimizer.state_dict(), **extra,
                       rng=ckpt.rng_state(self.env), workers=self.workers)
        ckpt.save_atomic(payload, self.checkpoint_path)
        self.saved = {k: payload[k] for k in ckpt.POLICY_FILE_FIELDS if k in payload}  # finish() writes policy.pt

    def evaluate(self, agents: list[int], trials: int, policies: list[str], workers: int | str = 1) -> list[dict]:
        """Rows of ``policies`` (the trained network is ``"learned"``) on the run's evaluation
        states (``eval.seed``), ``workers`` processes side by side (the rows do not depend on it)."""
        cfg = self.cfg
        self.net.eval()
        rows = evaluate(task=cfg.task, policies=policies, agents=agents, trials=trials, seed=cfg.eval.seed,
                        env_kwargs={**OmegaConf.to_container(cfg.env.params), **observation_options(cfg)},
                        make_policy=PolicyByName(self.net),
                        workers=workers, device=cfg.device, progress=False)
        self.net.train()
        return rows

    def batches(self, net, start: int, *, desc: str) -> Iterator[int]:
        """The batch indices ``start .. train.iterations - 1`` under a progress bar
        (``self.bar``), after the logger and the baselines' evaluation (logged at ``start``)."""
        cfg = self.cfg
        self.net = net
        self.logger = make_logger(cfg.logger.backend, self.out_dir)
        if cfg.eval.interval and cfg.eval.baselines:
            rows = self.evaluate(list(cfg.eval.agents), cfg.eval.trials, list(cfg.eval.baselines))
            log_metrics(self.logger, eval_metrics(rows), start)
        total = cfg.train.iterations
        self.bar = tqdm(range(start, total), initial=start, total=total, desc=desc, disable=not self.progress)
        yield from self.bar

    def end_of_batch(self, done: int, metrics: dict, *, save: Callable[[int, dict], None]) -> None:
        """After ``done`` batches: periodic evaluation, resident memory, logging, periodic checkpoint."""
        cfg = self.cfg
        if cfg.eval.interval and (done % cfg.eval.interval == 0 or done == cfg.train.iterations):
            metrics.update(eval_metrics(self.evaluate(list(cfg.eval.agents), cfg.eval.trials, ["learned"])))
        metrics["system/rss_mib"] = resident_mib()
        log_metrics(self.logger, metrics, done)
        self.history.append(metrics)
        if done % cfg.logger.checkpoint_interval == 0 or done == cfg.train.iterations:
            save(done, metrics)

    def finish(self, collection) -> list[dict]:
        """Stop the collector; ``policy.pt``; the final table (baselines and the learned
        policy, on ``eval.workers`` processes; the periodic evaluations stay in this process,
        too small to pay for starting workers) and its files, unless ``eval.final_agents`` is
        empty."""
        collection.shutdown()
        cfg = self.cfg
        last = self.saved if self.saved is not None else ckpt.load(self.checkpoint_path)  # a finished run resumed
        ckpt.export_policy(last, self.out_dir / "policy.pt")  # the same fields either way
        if not cfg.eval.final_agents:  # e.g. a curriculum phase before the last
            print(f"wrote {self.checkpoint_path} and {self.out_dir / 'policy.pt'}")
            return []
        workers = cfg.eval.workers  # "auto": every core unless the table is small
        wrappers = (SHIELD_PREFIX if cfg.eval.shield else "") + (GUARD_PREFIX if cfg.eval.guard else "")
        deployed = f"{wrappers}learned"  # as a robot runs it
        policies = [*cfg.eval.baselines, "learned", *([deployed] if wrappers else [])]
        rows = self.evaluate(list(cfg.eval.final_agents), cfg.eval.final_trials, policies, workers=workers)
        write_results(rows, self.out_dir / "eval")
        print(format_table(rows))
        print(f"wrote {self.checkpoint_path}, {self.out_dir / 'policy.pt'} and {self.out_dir / 'eval'}")
        return rows
