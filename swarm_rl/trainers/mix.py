"""Training on several swarm sizes at once (``env.mix``).

``env.mix`` lists further training envs, each a map of ``env`` fields
(:data:`MIX_FIELDS`) over the run's own, e.g.

    env:
      num_agents: 10
      mix: [{num_agents: 50, num_envs: 20, start: mixed, patch_of: 0}]

Every DAgger batch is collected on the run's env and on each mixed env, with the same
weights; each env's segments go to a replay buffer of their own (a swarm's segment holds
all its agents, so sizes cannot share one), and every update averages the imitation loss
over a segment batch of each. The policy then learns the sizes together instead of one
after the other, which a :mod:`~swarm_rl.trainers.curriculum` of phases does (and each
phase forgets what the one before taught).

A mixed env's batches are seeded from ``mix_seed(seed, i)`` instead of ``seed``, so its
starts are its own; the checkpoint keeps each buffer and env generator, and a killed run
resumes exactly.
"""

from __future__ import annotations

import numpy as np
from omegaconf import DictConfig, OmegaConf

MIX_FIELDS = ("num_agents", "num_envs", "start", "patch_of")  # what an env.mix entry may set


def mix_seed(seed: int, index: int) -> int:
    """The seed of mixed env ``index`` of a run seeded ``seed`` (its own stream)."""
    return int(np.random.SeedSequence([seed, 1 + index, 7]).generate_state(1)[0])


def mix_configs(cfg: DictConfig) -> list[DictConfig]:
    """The run's config with each ``env.mix`` entry's fields, validated (a ValueError naming
    ``env.mix[i]`` and the field); empty without ``env.mix``."""
    from swarm_rl.trainers.config import load_config

    out = []
    for i, entry in enumerate(cfg.env.mix):
        if not isinstance(entry, DictConfig):
            raise ValueError(f"config field env.mix[{i}] must be a map of env fields, e.g. {{num_agents: 50}}, "
                             f"got {entry!r}")
        unknown = sorted(set(entry) - set(MIX_FIELDS))
        if unknown:
            raise ValueError(f"config field env.mix[{i}] may set {', '.join(MIX_FIELDS)}, not {', '.join(unknown)}")
        base = OmegaConf.to_container(cfg)
        base["env"] = {**base["env"], **OmegaConf.to_container(entry), "mix": []}
        base["curriculum"] = []
        try:
            out.append(load_config([], base=base))
        except ValueError as error:
            raise ValueError(f"env.mix[{i}]: {error}") from None
    return out


class MixedEnv:
    """One ``env.mix`` entry's training env: built like the run's (expert labels, the
    training options of its config), seeded :func:`mix_seed`."""

    def __init__(self, cfg: DictConfig, index: int, *, device, expert_labels: bool = True):
        from swarm_rl.tasks import make_env
        from swarm_rl.trainers.config import observation_options, training_env_options, training_params

        self.cfg, self.index = cfg, index
        self.seed = mix_seed(cfg.seed, index)
        self.env_kwargs = {"expert_labels": expert_labels, **training_env_options(cfg), **observation_options(cfg),
                           **training_params(cfg)}
        self.env = make_env(cfg.task, num_agents=cfg.env.num_agents, batch_size=[cfg.env.num_envs], seed=self.seed,
                            device=device, **self.env_kwargs)
