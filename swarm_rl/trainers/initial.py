"""The network a training run starts from: random, or the policy of a checkpoint (``init``).

Both trainers start from ``init``: PPO fine-tunes an imitation checkpoint, and imitation
can continue another policy in a new setting (a curriculum stage: a policy trained on
K = 10 imitating the expert on larger swarms). A checkpoint brings its architecture
(``comm_size``, ``model.*``) and the observation it was trained on (``env.observe``);
:func:`adopt_init` writes them into the run's config before anything is built from it.
"""

from __future__ import annotations

import copy

from omegaconf import DictConfig, open_dict

from swarm_rl.io import checkpoint as ckpt
from swarm_rl.modules.policy import DistributedPolicyNet

NET_FIELDS = ("hidden", "aggregate", "input_norm", "self_messages")  # model.* fields of net.config()


def adopt_init(cfg: DictConfig) -> DictConfig:
    """A copy of ``cfg`` with the ``init`` checkpoint's architecture and observation blocks
    (``cfg`` itself when ``init`` is ``"none"``)."""
    if cfg.init == "none":
        return cfg
    payload = ckpt.load(cfg.init, require=ckpt.POLICY_FIELDS)
    net = ckpt.build_net(payload)
    cfg = copy.deepcopy(cfg)
    with open_dict(cfg):
        cfg.env.observe = ckpt.observed_blocks(payload)
        cfg.comm_size = net.comm_size
        for name in NET_FIELDS:
            cfg.model[name] = net.config()[name]
    return cfg


def initial_net(cfg: DictConfig, env) -> tuple[DistributedPolicyNet, dict | None]:
    """The network to train, on the env's device (initialised on the CPU), and the ``init``
    checkpoint's payload (``None`` with ``init=none``); a ValueError naming the field where
    the checkpoint does not fit the env (task, bins, observation size, geometry)."""
    if cfg.init == "none":
        net = DistributedPolicyNet(obs_dim=env.observation_dim, num_bins=env.num_bins,
                                   comm_size=cfg.comm_size, block_scales=env.observation_scales, **cfg.model)
        return net.to(env.device), None
    payload = ckpt.load(cfg.init, require=ckpt.POLICY_FIELDS)
    ckpt.check_compatible(payload, task=cfg.task, num_bins=env.num_bins, obs_dim=env.observation_dim,
                          geometry=env.geometry)
    return ckpt.build_net(payload).train().to(env.device), payload
