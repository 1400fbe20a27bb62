"""DAgger-style imitation of the centralized expert with truncated BPTT through messages.

The learner drives (with probability ``beta`` a swarm executes the expert's action
instead), every step is labelled by the expert, each collector batch is cut into
``l``-step segments, and Adam minimises the unrolled cross-entropy (``ImitationLoss``).
Without aggregation (``buffer.capacity = 0``, the paper's setting) the batch's segments are
used in time order, one update per ``l`` steps of the 10 parallel swarms; with aggregation
they join a capped replay buffer that updates sample from (packed: only the first step's
inflow, at half precision, and narrow integers; ``replay.py``).

Every batch starts from fresh resets, so a checkpoint at a batch boundary (network,
optimizer, RNG states, packed buffer) resumes a killed run exactly.
"""

from __future__ import annotations

import time
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from tensordict.nn import TensorDictSequential
from tqdm.auto import tqdm

from swarm_rl import keys
from swarm_rl.envs import make_env
from swarm_rl.modules.mixture import ExpertMixture
from swarm_rl.modules.policy import DistributedPolicyNet, make_actor
from swarm_rl.objectives import ImitationLoss
from swarm_rl.io import checkpoint as ckpt
from swarm_rl.trainers.collect import make_collection, resolve_workers
from swarm_rl.trainers.config import load_config, training_params, training_starts
from swarm_rl.trainers.replay import PackedReplayBuffer
from swarm_rl.trainers.loop import (
    end_of_batch,
    eval_postfix,
    final_evaluation,
    log_baselines,
    make_logger,
    policy_evaluator,
)

SEGMENT_KEYS = (keys.OBSERVATION, keys.NEIGHBOUR_BINS, keys.MESSAGE, keys.IS_INIT, keys.EXPERT_ACTION)


def to_segments(batch: TensorDictBase, length: int, select=SEGMENT_KEYS) -> TensorDictBase:
    """[E, T] collector batch -> [E, T / l, l] segments holding what the unroll (and the
    loss: the ``select`` keys) needs."""
    data = batch.select(*select).detach()
    return data.reshape(batch.shape[0], batch.shape[1] // length, length)


def train(cfg: DictConfig, *, resume: bool = False, progress: bool = True) -> dict:
    """Run (or, with ``resume``, continue) one imitation run.

    Returns ``history`` (the metrics of every batch run by this call), ``rows`` (the final
    evaluation table) and ``net`` (the trained network).
    """
    # ----- derived values --------------------------------------------------------
    torch.set_num_threads(cfg.train.threads)
    device = torch.device(cfg.device)  # validated by load_config
    out_dir = Path(cfg.logger.out_dir)
    checkpoint_path = out_dir / "checkpoint.pt"
    length, steps = cfg.loss.segment_length, cfg.collector.steps_per_batch
    state = ckpt.load(checkpoint_path) if resume else None
    torch.manual_seed(cfg.seed)

    workers = resolve_workers(cfg.collector.workers, num_envs=cfg.env.num_envs,
                              resumed=state.get("workers", 1) if state is not None else None)

    # ----- environment, policy, collector, loss ------------------------------------
    env_kwargs = {"expert_labels": True, **training_starts(cfg), **training_params(cfg)}
    base_env = make_env(cfg.task, num_agents=cfg.env.num_agents, batch_size=[cfg.env.num_envs],
                        seed=cfg.seed, device=device, **env_kwargs)
    net = DistributedPolicyNet(obs_dim=base_env.observation_dim, num_bins=base_env.num_bins,
                               comm_size=cfg.comm_size, **cfg.model).to(device)  # initialised on the CPU
    mixture = ExpertMixture(cfg.collector.beta)
    collection = make_collection(
        base_env=base_env, env_kwargs=env_kwargs, inflow_shape=net.inflow_shape,
        policy=TensorDictSequential(make_actor(net), mixture), steps=steps, seed=cfg.seed, workers=workers,
        backend=cfg.collector.backend, ray_address=cfg.collector.ray_address, threads=cfg.train.threads,
        device=device,
    )
    loss_fn = ImitationLoss(net)
    optimizer = torch.optim.Adam(net.parameters(), lr=cfg.train.lr)
    buffer = None
    if cfg.buffer.capacity:
        buffer = PackedReplayBuffer(capacity=cfg.buffer.capacity, batch_size=cfg.buffer.batch_size,
                                    num_agents=cfg.env.num_agents, num_bins=base_env.num_bins, device=device)
    start = 0
    if state is not None:
        ckpt.check_resumable(state, net, task=cfg.task, num_bins=base_env.num_bins, obs_dim=base_env.observation_dim)
        net.load_state_dict(state["state_dict"])
        optimizer.load_state_dict(state["optimizer"])
        ckpt.restore_rng(state, base_env)
        mixture.beta = state["beta"]
        if buffer is not None and state.get("buffer") is not None:
            buffer.load_state_dict(state["buffer"])
        start = state["iteration"]
    logger = make_logger(cfg, out_dir)
    env_params = {"d_lim": base_env.d_lim, "r_in": base_env.r_in, "num_sectors": base_env.num_sectors}
    config = OmegaConf.to_container(cfg)

    def save(iteration: int, metrics: dict) -> None:
        payload = ckpt.policy_payload(task=cfg.task, net=net, env_params=env_params, config=config)
        payload.update(
            iteration=iteration, metrics=metrics, optimizer=optimizer.state_dict(), beta=mixture.beta,
            rng=ckpt.rng_state(base_env), workers=workers,
            buffer=buffer.state_dict() if buffer is not None else None,
        )
        ckpt.save_atomic(payload, checkpoint_path)

    evaluate_policies = policy_evaluator(cfg, net)

    log_baselines(cfg, evaluate_policies, logger, start)

    # ----- training loop -----------------------------------------------------------
    metrics: dict = {}
    history: list[dict] = []
    bar = tqdm(range(start, cfg.train.iterations), initial=start, total=cfg.train.iterations,
               desc=f"dagger {cfg.task} n={cfg.comm_size}", disable=not progress)
    for iteration in bar:
        t0 = time.perf_counter()
        batch = collection.batch(iteration)
        t1 = time.perf_counter()
        segments = to_segments(batch, length)  # [E, T / l, l]
        if buffer is not None:
            buffer.extend(segments.reshape(-1, length))
            updates = [buffer.sample() for _ in range(segments.shape[1])]
        else:
            updates = [segments[:, u] for u in range(segments.shape[1])]
        losses, agreements = [], []
        for segment in updates:
            out = loss_fn(segment)
            optimizer.zero_grad(set_to_none=True)
            out["loss_imitation"].backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), cfg.train.grad_clip)
            optimizer.step()
            losses.append(out["loss_imitation"].item())
            agreements.append(out["agreement"].item())
        executed = (batch[keys.ACTION] == batch[keys.EXPERT_ACTION]).float().mean().item()
        metrics = {
            "train/loss": sum(losses) / len(losses),
            "train/agreement": sum(agreements) / len(agreements),
            "collect/executed_expert_agreement": executed,
            "collect/episodes_done": batch[("next", "done")].sum().item(),
            "collect/beta": mixture.beta,
            "time/collect_s": t1 - t0,
            "time/update_s": time.perf_counter() - t1,
        }
        mixture.beta *= cfg.collector.beta_decay
        done = iteration + 1
        end_of_batch(cfg, done, metrics, logger=logger, history=history, evaluate_policies=evaluate_policies,
                     save=save)
        bar.set_postfix(loss=f"{metrics['train/loss']:.3f}", agree=f"{metrics['train/agreement']:.2f}", **eval_postfix(metrics))
    collection.shutdown()

    # ----- final evaluation ----------------------------------------------------------
    rows = final_evaluation(cfg, evaluate_policies, checkpoint_path, out_dir)
    return {"history": history, "rows": rows, "net": net}


def main(overrides: list[str] | None = None, *, resume: bool = False, progress: bool = True) -> dict:
    """``swarm-rl train [key=value ...] [--resume]``"""
    return train(load_config(overrides), resume=resume, progress=progress)
