"""Reward-based fine-tuning of the distributed policy with PPO (``stage=finetune``).

Starts from an imitation checkpoint (``init=<file>``: the network, its architecture and a
frozen copy as the reference of the optional KL term) or from a random initialisation
(``init=none``, the same architecture as imitation, for the sample-efficiency comparison).
A torchrl ``Collector`` samples actions from the policy (with their log-probabilities),
the swarms' team reward is ``("agents", "reward")`` (weights: ``env.params``, see
:mod:`swarm_rl.envs.rewards`), GAE with a centralized critic gives the advantages, and
each batch is cut into ``l``-step segments on which ``FinetuneLoss`` recomputes the
log-probabilities through the unrolled messages, for ``ppo.epochs`` passes of shuffled
minibatches. During the first ``ppo.critic_warmup`` batches only the critic learns.

As in imitation, every batch starts from fresh resets, so a checkpoint at a batch boundary
(policy, critic, optimizer, RNG states) resumes a killed run exactly.
"""

from __future__ import annotations

import time
from pathlib import Path

import torch
from omegaconf import DictConfig

from swarm_rl import keys
from swarm_rl.io import checkpoint as ckpt
from swarm_rl.modules.critic import CentralizedCritic, make_critic, state_inputs
from swarm_rl.modules.policy import DistributedPolicyNet, make_actor
from swarm_rl.objectives.ppo import FinetuneLoss
from swarm_rl.tasks import get_task
from swarm_rl.trainers.dagger import to_segments
from swarm_rl.trainers.initial import adopt_init, initial_net
from swarm_rl.trainers.loop import eval_postfix
from swarm_rl.trainers.run import Run

PPO_KEYS = (keys.OBSERVATION, keys.NEIGHBOUR_BINS, keys.MESSAGE, keys.IS_INIT, keys.ACTION,
            keys.ACTION_LOG_PROB, keys.ADVANTAGE, keys.VALUE_TARGET, keys.STATE)
def build_networks(cfg: DictConfig, env) -> tuple[DistributedPolicyNet, DistributedPolicyNet | None]:
    """The policy to train and the frozen reference of the KL term (``None`` with
    ``init=none``), on the env's device."""
    net, payload = initial_net(cfg, env)
    if payload is None:
        return net, None
    return net, ckpt.build_net(payload).requires_grad_(False).to(env.device)


def train(cfg: DictConfig, *, resume: bool = False, progress: bool = True) -> dict:
    """Run (or, with ``resume``, continue) one PPO run; returns ``history``, ``rows``, ``net``."""
    # ----- run, policy, critic, collector, loss ------------------------------------
    cfg = adopt_init(cfg)  # the init checkpoint's architecture and observation
    run = Run.start(cfg, resume=resume, expert_labels=False, progress=progress)
    length, ppo = cfg.loss.segment_length, cfg.ppo
    net, reference = build_networks(cfg, run.env)
    task = get_task(cfg.task)
    critic = CentralizedCritic(inputs=state_inputs(run.env), points=task.critic_points, swarm=task.swarm_state,
                               hidden=list(ppo.critic_hidden)).to(run.device)
    collection = run.collection(make_actor(net, log_prob=True), inflow_shape=net.inflow_shape)
    loss_fn = FinetuneLoss(net=net, critic=make_critic(critic), reference=reference,
                           clip_epsilon=ppo.clip_epsilon, entropy_coef=ppo.entropy_coef,
                           critic_coef=ppo.critic_coef, kl_coef=ppo.kl_coef if reference is not None else 0.0,
                           gamma=ppo.gamma, lmbda=ppo.lmbda)
    optimizer = torch.optim.Adam([{"params": net.parameters(), "lr": cfg.train.lr},
                                  {"params": critic.parameters(), "lr": ppo.critic_lr}])
    start = run.restore(net, optimizer, modules={"critic": critic})

    def save(iteration: int, metrics: dict) -> None:
        run.save(iteration, metrics, net, optimizer, critic=critic.state_dict())

    # ----- training loop -----------------------------------------------------------
    for iteration in run.batches(net, start, desc=f"ppo {cfg.task} init={Path(cfg.init).name}"):
        t0 = time.perf_counter()
        batch = collection.batch(iteration)
        t1 = time.perf_counter()
        loss_fn.advantages(batch)
        segments = to_segments(batch, length, PPO_KEYS).reshape(-1, length)  # [N, l]
        critic_only = iteration < ppo.critic_warmup
        sums: dict[str, float] = {}
        updates = 0
        for _ in range(ppo.epochs):
            for idx in torch.randperm(segments.shape[0], device="cpu").split(ppo.minibatch_size):
                out = loss_fn(segments[idx])
                optimizer.zero_grad(set_to_none=True)
                (out["loss_critic"] if critic_only else out["loss"]).backward()
                torch.nn.utils.clip_grad_norm_(net.parameters(), cfg.train.grad_clip)
                torch.nn.utils.clip_grad_norm_(critic.parameters(), cfg.train.grad_clip)
                optimizer.step()
                for name in ("loss_objective", "loss_critic", "loss_kl", "entropy", "clip_fraction", "kl_approx"):
                    sums[name] = sums.get(name, 0.0) + out[name].item()
                updates += 1
        metrics = {f"train/{name}": value / updates for name, value in sums.items()}
        metrics.update({
            "train/critic_only": float(critic_only),
            "collect/reward_per_step": batch[("next", keys.TEAM_REWARD)].mean().item(),
            "collect/goals_reached": batch[("next", keys.TERMINATED)].sum().item(),
            "time/collect_s": t1 - t0,
            "time/update_s": time.perf_counter() - t1,
        })
        run.end_of_batch(iteration + 1, metrics, save=save)
        run.bar.set_postfix(reward=f"{metrics['collect/reward_per_step']:.2f}", **eval_postfix(metrics))

    # ----- final evaluation ----------------------------------------------------------
    rows = run.finish(collection)
    return {"history": run.history, "rows": rows, "net": net}
