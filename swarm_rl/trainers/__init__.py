"""Training stages: ``dagger`` (imitation of the centralized expert) and ``finetune_ppo``."""

from __future__ import annotations


def train(cfg, *, resume: bool = False, progress: bool = True) -> dict:
    """The trainer of ``cfg.stage`` on a validated config, phase by phase when it has a
    ``curriculum`` (:mod:`swarm_rl.trainers.curriculum`): what ``swarm-rl train`` runs."""
    from swarm_rl.trainers import dagger, finetune_ppo
    from swarm_rl.trainers.curriculum import train_phases

    trainer = finetune_ppo if cfg.stage == "finetune" else dagger
    return train_phases(cfg, trainer.train, resume=resume, progress=progress)
