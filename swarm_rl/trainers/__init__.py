"""Training stages: ``dagger`` (imitation of the centralized expert) and ``finetune_ppo``."""

from __future__ import annotations


def train(cfg, *, resume: bool = False, progress: bool = True) -> dict:
    """The trainer of ``cfg.stage`` on a validated config: what ``swarm-rl train`` runs."""
    from swarm_rl.trainers import dagger, finetune_ppo

    trainer = finetune_ppo if cfg.stage == "finetune" else dagger
    return trainer.train(cfg, resume=resume, progress=progress)
