"""A training run in phases: the config trains first, then each ``curriculum`` entry trains
on from the policy the phase before it left.

``curriculum`` is a list of override maps (dotted keys, as on the command line), e.g.

    curriculum:
      - {env.num_agents: 50, env.num_envs: 20, env.start: mixed, train.iterations: 50, train.lr: 1.0e-3}

Phase ``i + 1`` is the run's config with the entry's overrides and ``init`` set to phase
``i``'s ``policy.pt`` (:mod:`swarm_rl.trainers.initial`: the architecture and observation
blocks come with it), so a policy learned on small swarms goes on imitating the expert on
larger ones or on other start shapes. Each phase is an ordinary run: phase ``i`` of ``N``
writes ``<out_dir>/phase<i>`` for ``i < N``, the last writes ``<out_dir>`` itself (its
``policy.pt`` is the run's policy and its final table the run's), and only the last phase
evaluates its final table. ``--resume`` skips the phases that finished (their
``policy.pt`` exists) and continues the first that did not from its checkpoint.
"""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig, OmegaConf, open_dict

from swarm_rl.trainers.config import load_config


FIXED = ("curriculum", "init", "logger.out_dir", "stage", "task")  # what the curriculum sets or keeps


def _entry(entry, index: int) -> dict:
    """A curriculum entry's overrides as a nested map (``{"env": {"num_agents": 50}}``)."""
    if not isinstance(entry, DictConfig):
        raise ValueError(f"config field curriculum[{index}] must be a map of overrides, e.g. "
                         f"{{env.num_agents: 50}}, got {entry!r}")
    nested = OmegaConf.create()
    for key, value in OmegaConf.to_container(entry).items():
        if key in FIXED:
            raise ValueError(f"config field curriculum[{index}] may not set {key} (the curriculum sets it)")
        OmegaConf.update(nested, key, value, merge=True)
    return OmegaConf.to_container(nested)


def phases(cfg: DictConfig) -> list[DictConfig]:
    """The validated config of every phase (one phase when ``curriculum`` is empty: ``cfg``);
    a ValueError naming ``curriculum[i]`` and the field where an entry is wrong."""
    if not cfg.curriculum:
        return [cfg]
    out_dir = Path(cfg.logger.out_dir)
    base = OmegaConf.to_container(cfg)
    base["curriculum"] = []
    entries = list(cfg.curriculum)
    configs, previous = [], None
    for i in range(len(entries) + 1):
        last = i == len(entries)
        folder = out_dir if last else out_dir / f"phase{i}"
        fixed = [f"logger.out_dir={folder}"] + ([] if previous is None else [f"init={previous}"])
        try:
            merged = base if i == 0 else OmegaConf.to_container(OmegaConf.merge(base, _entry(entries[i - 1], i - 1)))
            phase = load_config(fixed, base=merged)
        except ValueError as error:
            where = "the first phase" if i == 0 else f"curriculum[{i - 1}]"
            raise ValueError(f"{where}: {error}") from None
        if not last:
            with open_dict(phase):
                phase.eval.final_agents = []  # only the last phase's table is the run's
        configs.append(phase)
        previous = folder / "policy.pt"
    return configs


def train_phases(cfg: DictConfig, train_one, *, resume: bool = False, progress: bool = True) -> dict:
    """``train_one(phase_cfg, resume=..., progress=...)`` for every phase in order (see the
    module docstring); the last phase's result."""
    configs = phases(cfg)
    result = None
    for i, phase in enumerate(configs):
        folder = Path(phase.logger.out_dir)
        if resume and i < len(configs) - 1 and (folder / "policy.pt").is_file():
            continue  # finished before the run was stopped
        result = train_one(phase, resume=resume and (folder / "checkpoint.pt").is_file(), progress=progress)
    return result
