"""DAgger-style imitation of the centralized expert with truncated BPTT through messages.

The learner drives (with probability ``beta`` a swarm executes the expert's action
instead), every step is labelled by the expert, each collector batch is cut into
``l``-step segments, and Adam minimises the unrolled cross-entropy (``ImitationLoss``).
Without aggregation (``buffer.capacity = 0``, the paper's setting) the batch's segments are
used in time order, one update per ``l`` steps of the 10 parallel swarms; with aggregation
they join a capped replay buffer that updates sample from (packed: only the first step's
inflow, at half precision, and narrow integers; ``replay.py``).

``env.mix`` collects further swarm sizes beside the run's every batch, each into a buffer
of its own, and every update averages the loss over a segment batch of each (``mix.py``).
``init=<checkpoint>`` starts from another run's policy instead of random weights (its
architecture and observation blocks with it): a curriculum stage, e.g. a K = 10 policy
imitating the expert on K = 50 swarms.

Every batch starts from fresh resets, so a checkpoint at a batch boundary (network,
optimizer, RNG states, packed buffer) resumes a killed run exactly.
"""

from __future__ import annotations

import time

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from tensordict.nn import TensorDictSequential

from swarm_rl import keys
from swarm_rl.modules.mixture import ExpertMixture
from swarm_rl.modules.policy import make_actor
from swarm_rl.objectives import ImitationLoss
from swarm_rl.trainers.config import load_config
from swarm_rl.trainers.initial import adopt_init, initial_net
from swarm_rl.trainers.mix import MixedEnv, mix_configs
from swarm_rl.trainers.loop import eval_postfix
from swarm_rl.trainers.replay import PackedReplayBuffer
from swarm_rl.trainers.run import Run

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
    # ----- run, policy, collector, loss --------------------------------------------
    cfg = adopt_init(cfg)  # a curriculum stage: the init checkpoint's architecture and observation
    run = Run.start(cfg, resume=resume, expert_labels=True, progress=progress)
    env, length = run.env, cfg.loss.segment_length
    net, _ = initial_net(cfg, env)
    mixture = ExpertMixture(cfg.collector.beta)
    prefetch = bool(cfg.collector.prefetch) and run.device.type == "cpu"  # worker processes: the CPU only
    if run.state is not None:  # refused before any collection worker starts
        _check_resumable_collection(run.state, cfg, prefetch=prefetch)
    policy = TensorDictSequential(make_actor(net), mixture)
    mixed = [MixedEnv(mcfg, i, device=run.device) for i, mcfg in enumerate(mix_configs(cfg))]  # env.mix
    collections = [run.collection(policy, inflow_shape=net.inflow_shape, prefetch=prefetch),
                   *(run.collection(policy, inflow_shape=net.inflow_shape, prefetch=prefetch, mixed=m) for m in mixed)]
    collection = collections[0]
    loss_fn = ImitationLoss(net, hold_weight=cfg.loss.hold_weight, keep_links=cfg.loss.keep_links)
    select = (*SEGMENT_KEYS, keys.ALLOWED_ACTIONS) if cfg.loss.keep_links else SEGMENT_KEYS
    optimizer = torch.optim.Adam(net.parameters(), lr=cfg.train.lr)
    scheduler = None
    if cfg.train.lr_schedule == "cosine":
        scheduler = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, T_max=cfg.train.iterations)
    buffers = []  # one per env: the run's, then env.mix's
    if cfg.buffer.capacity:
        buffers = [PackedReplayBuffer(capacity=cfg.buffer.capacity, batch_size=cfg.buffer.batch_size,
                                      num_agents=k, num_bins=env.num_bins, device=run.device)
                   for k in (cfg.env.num_agents, *(m.cfg.env.num_agents for m in mixed))]
    buffer = buffers[0] if buffers else None
    try:
        start = run.restore(net, optimizer)
    except ValueError:
        for c in collections:
            c.shutdown()  # their worker processes end with the refused run
        raise
    in_flight = None  # prefetch: the weights that collect the batch after the checkpoint's
    if run.state is not None:
        mixture.beta = run.state["beta"]
        if buffer is not None and run.state.get("buffer") is not None:
            buffer.load_state_dict(run.state["buffer"])
        for m, b, saved in zip(mixed, buffers[1:], run.state.get("mix", []), strict=True):
            b.load_state_dict(saved["buffer"])
            m.env.rng.set_state(saved["env_rng"])
        in_flight = run.state.get("collector_policy")  # None after the run's last batch
        if scheduler is not None:
            scheduler.load_state_dict(run.state["scheduler"])
    total = cfg.train.iterations

    def save(iteration: int, metrics: dict) -> None:
        run.save(iteration, metrics, net, optimizer, beta=mixture.beta,
                 buffer=buffer.state_dict() if buffer is not None else None,
                 mix=[{"buffer": b.state_dict(), "env_rng": m.env.rng.get_state()} for m, b in zip(mixed, buffers[1:])],
                 scheduler=scheduler.state_dict() if scheduler is not None else None,
                 prefetch=prefetch,
                 collector_policy=collection.sent_weights() if prefetch and iteration < total else None)

    # ----- training loop -----------------------------------------------------------
    if prefetch and start < total:
        for c in collections:
            c.start(start, weights=in_flight)
    for iteration in run.batches(net, start, desc=f"dagger {cfg.task} n={cfg.comm_size}"):
        t0 = time.perf_counter()
        if prefetch:
            batches = [c.result() for c in collections]
            if iteration + 1 < total:  # collected while this batch's updates run
                for c in collections:
                    c.start(iteration + 1)
        else:
            batches = [c.batch(iteration) for c in collections]
        batch = batches[0]
        t1 = time.perf_counter()
        if buffers:
            for b, data in zip(buffers, batches, strict=True):
                b.extend(to_segments(data, length, select).reshape(-1, length))  # [E T / l, l]
            per_batch = cfg.buffer.updates or cfg.collector.steps_per_batch // length
            updates = [[b.sample() for b in buffers] for _ in range(per_batch)]
        else:
            segments = to_segments(batch, length, select)  # [E, T / l, l]
            updates = [[segments[:, u]] for u in range(segments.shape[1])]
        losses, agreements, unsafe = [], [], []
        for group in updates:  # a segment batch of each env: the loss averaged over them
            outs = [loss_fn(segment) for segment in group]
            loss = sum(out["loss_imitation"] for out in outs) / len(outs)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), cfg.train.grad_clip)
            optimizer.step()
            losses.append(loss.item())
            agreements.append(sum(out["agreement"].item() for out in outs) / len(outs))
            if "unsafe" in outs[0].keys():
                unsafe.append(sum(out["unsafe"].item() for out in outs) / len(outs))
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
        if unsafe:  # the learner's most likely action would break a link (loss.keep_links)
            metrics["train/unsafe"] = sum(unsafe) / len(unsafe)
        mixture.beta *= cfg.collector.beta_decay
        if scheduler is not None:
            metrics["train/lr"] = scheduler.get_last_lr()[0]
            scheduler.step()
        run.end_of_batch(iteration + 1, metrics, save=save)
        run.bar.set_postfix(loss=f"{metrics['train/loss']:.3f}", agree=f"{metrics['train/agreement']:.2f}",
                            **eval_postfix(metrics))

    # ----- final evaluation ----------------------------------------------------------
    for c in collections[1:]:
        c.shutdown()
    rows = run.finish(collection)
    return {"history": run.history, "rows": rows, "net": net}


def _check_resumable_collection(state: dict, cfg: DictConfig, *, prefetch: bool) -> None:
    """A ValueError where the config would not continue the checkpoint's run exactly."""
    if state.get("prefetch", False) != prefetch:
        raise ValueError(f"config field collector.prefetch: the checkpoint was collected with "
                         f"collector.prefetch={not prefetch}; resume with that value to continue it exactly")
    saved_mix = state.get("config", {}).get("env", {}).get("mix", [])
    if OmegaConf.to_container(cfg.env.mix) != saved_mix:
        raise ValueError(f"config field env.mix: the checkpoint was trained with env.mix={saved_mix}; resume with "
                         f"that value to continue it exactly")
    if (cfg.train.lr_schedule == "cosine") != (state.get("scheduler") is not None):
        was = "cosine" if state.get("scheduler") is not None else "constant"
        raise ValueError(f"config field train.lr_schedule: the checkpoint was trained with a {was} learning "
                         f"rate; resume with train.lr_schedule={was}")


def main(overrides: list[str] | None = None, *, resume: bool = False, progress: bool = True) -> dict:
    """``swarm-rl train [key=value ...] [--resume]``"""
    return train(load_config(overrides), resume=resume, progress=progress)
