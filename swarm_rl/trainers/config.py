"""Training configuration: typed sections, YAML defaults per task, validated overrides.

``load_config(["task=particle_assignment", "comm_size=2", "seed=3"])`` reads the task's
default config (:attr:`swarm_rl.tasks.Task.config`, ``finetune_config`` with ``stage=finetune``) over
the dataclass defaults, applies the overrides, rejects unknown keys and wrongly typed
values (so ``lr=1e-3`` is a float, not a string), and checks the values' ranges, each with
an error naming the field.
"""

from __future__ import annotations

import math

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from swarm_rl.devices import check_device
from swarm_rl.core.blocks import BLOCKS
from swarm_rl.envs.checks import observation_blocks
from swarm_rl.envs.starts import START_OPTIONS, start_families
from swarm_rl.tasks import get_task, task_names
from swarm_rl.modules.policy import AGGREGATES, INPUT_NORMS
from swarm_rl.trainers.collect import BACKENDS, EXPLORATIONS
from swarm_rl.trainers.fields import LR_SCHEDULES, STAGES, TrainConfig


def _valid_keys(field_name: str) -> str:
    """``"; valid keys of train: iterations, lr, ..."`` for a key its section lacks (else "")."""
    section, *_ = field_name.rsplit(".", 1) if "." in field_name else ("",)
    schema = OmegaConf.structured(TrainConfig)
    node = OmegaConf.select(schema, section) if section else schema
    if not isinstance(node, DictConfig) or field_name.rsplit(".", 1)[-1] in node:
        return ""
    return f"; valid keys of {section or 'the config'}: {', '.join(node.keys())}"


def _check(cfg: DictConfig) -> None:
    def need(ok: bool, name: str, rule: str) -> None:
        if not ok:
            raise ValueError(f"config field {name} {rule}, got {OmegaConf.select(cfg, name)!r}")

    need(cfg.task in task_names(), "task", f"must be one of {', '.join(task_names())}")
    need(cfg.stage in STAGES, "stage", f"must be one of {STAGES}")
    check_device(cfg.device, field="config field device")
    need("device" not in cfg.env.params, "env.params", "must not set device (the top-level field device does)")
    need(cfg.comm_size >= 0, "comm_size", "must be >= 0")
    need(cfg.env.num_agents >= 1, "env.num_agents", "must be >= 1")
    need(cfg.env.num_envs >= 1, "env.num_envs", "must be >= 1")
    need(cfg.env.patch_of == 0 or cfg.env.patch_of > cfg.env.num_agents, "env.patch_of",
         f"must be 0 or greater than env.num_agents ({cfg.env.num_agents})")
    starts = get_task(cfg.task).starts  # the task takes start families and patches
    need(cfg.env.patch_of == 0 or starts, "env.patch_of", f"must be 0: the {cfg.task} task has no patch starts")
    try:
        start_families(cfg.env.start)
    except ValueError:
        need(False, "env.start", f"must be one of {', '.join(START_OPTIONS)}, or these joined by '+' (mixed+line)")
    need(cfg.env.start == "disc" or starts, "env.start", f"must be 'disc': the {cfg.task} task has no start families")
    need(cfg.env.goal_hold >= 0, "env.goal_hold", "must be >= 0")
    task_blocks = tuple(get_task(cfg.task).env.task_blocks)
    try:
        observation_blocks(list(cfg.env.observe), task_blocks)  # the env's own rule
    except ValueError:
        need(False, "env.observe", f"must list distinct blocks among {', '.join((*BLOCKS, *task_blocks))}")
    for name in ("observe", "shield_labels"):
        need(name not in cfg.env.params, f"env.params.{name}", f"is set by the field env.{name}")
    need(cfg.model.aggregate in AGGREGATES, "model.aggregate", f"must be one of {', '.join(AGGREGATES)}")
    need(cfg.model.input_norm in INPUT_NORMS, "model.input_norm", f"must be one of {', '.join(INPUT_NORMS)}")
    need(len(cfg.model.hidden) >= 1 and all(isinstance(h, int) and h >= 1 for h in cfg.model.hidden),
         "model.hidden", "must be a non-empty list of positive integers")
    need(cfg.loss.segment_length >= 1, "loss.segment_length", "must be >= 1")
    need(math.isfinite(cfg.loss.hold_weight) and cfg.loss.hold_weight > 0, "loss.hold_weight",
         "must be a finite number > 0")
    need(math.isfinite(cfg.loss.keep_links) and cfg.loss.keep_links >= 0, "loss.keep_links",
         "must be a finite number >= 0")
    need(not cfg.loss.keep_links or cfg.env.shield_labels, "loss.keep_links",
         "> 0 needs env.shield_labels=true (the env then emits the actions that keep every link)")
    need(cfg.collector.steps_per_batch % cfg.loss.segment_length == 0, "collector.steps_per_batch",
         f"must be a multiple of loss.segment_length ({cfg.loss.segment_length})")
    need(0.0 <= cfg.collector.beta <= 1.0, "collector.beta", "must lie in [0, 1]")
    need(0.0 <= cfg.collector.beta_decay <= 1.0, "collector.beta_decay", "must lie in [0, 1]")
    need(cfg.collector.exploration in EXPLORATIONS, "collector.exploration", f"must be one of {tuple(EXPLORATIONS)}")
    need(cfg.stage != "finetune" or cfg.collector.exploration == "random", "collector.exploration",
         "must be 'random' with stage=finetune (PPO learns from sampled actions)")
    workers = cfg.collector.workers
    need(workers == "auto" or (type(workers) is int and 1 <= workers <= cfg.env.num_envs), "collector.workers",
         f"must be 'auto' or an integer in [1, env.num_envs = {cfg.env.num_envs}]")
    need(cfg.collector.backend in BACKENDS, "collector.backend", f"must be one of {', '.join(BACKENDS)}")
    need(cfg.collector.backend == "local" or cfg.env.num_envs % (1 if workers == "auto" else workers) == 0,
         "collector.workers", f"must divide env.num_envs ({cfg.env.num_envs}) with collector.backend=ray")
    need(not (cfg.collector.prefetch and cfg.collector.backend == "ray"), "collector.prefetch",
         "prefetching runs local worker processes: set collector.prefetch=false with collector.backend=ray")
    need(cfg.buffer.capacity >= 0, "buffer.capacity", "must be >= 0")
    need(cfg.buffer.batch_size >= 1, "buffer.batch_size", "must be >= 1")
    need(cfg.buffer.updates >= 0, "buffer.updates", "must be >= 0 (0: one update per loss.segment_length steps)")
    need(cfg.ppo.epochs >= 1, "ppo.epochs", "must be >= 1")
    need(cfg.ppo.minibatch_size >= 1, "ppo.minibatch_size", "must be >= 1")
    need(cfg.ppo.clip_epsilon > 0, "ppo.clip_epsilon", "must be > 0")
    need(0.0 < cfg.ppo.gamma <= 1.0, "ppo.gamma", "must lie in (0, 1]")
    need(0.0 <= cfg.ppo.lmbda <= 1.0, "ppo.lmbda", "must lie in [0, 1]")
    for name in ("entropy_coef", "critic_coef", "kl_coef"):
        need(cfg.ppo[name] >= 0, f"ppo.{name}", "must be >= 0")
    need(len(cfg.ppo.critic_hidden) >= 1 and all(isinstance(h, int) and h >= 1 for h in cfg.ppo.critic_hidden),
         "ppo.critic_hidden", "must be a non-empty list of positive integers")
    need(cfg.ppo.critic_lr > 0, "ppo.critic_lr", "must be > 0")
    need(cfg.ppo.critic_warmup >= 0, "ppo.critic_warmup", "must be >= 0")
    need(cfg.train.iterations >= 1, "train.iterations", "must be >= 1")
    need(cfg.train.lr > 0, "train.lr", "must be > 0")
    need(cfg.train.lr_schedule in LR_SCHEDULES, "train.lr_schedule", f"must be one of {LR_SCHEDULES}")
    need(cfg.train.grad_clip > 0, "train.grad_clip", "must be > 0")
    need(cfg.train.threads >= 1, "train.threads", "must be >= 1")
    need(cfg.eval.interval >= 0, "eval.interval", "must be >= 0")
    need(cfg.eval.trials >= 1 and cfg.eval.final_trials >= 1, "eval.trials", "must be >= 1")
    need(cfg.eval.workers == "auto" or (type(cfg.eval.workers) is int and cfg.eval.workers >= 1), "eval.workers",
         "must be 'auto' or an integer >= 1")
    need(not cfg.eval.guard or get_task(cfg.task).guard is not None, "eval.guard",
         f"must be false: the {cfg.task} task has no guard law (swarm_rl/deploy/guard.py)")
    need(cfg.logger.backend in ("csv", "tensorboard", "none"), "logger.backend",
         "must be 'csv', 'tensorboard' or 'none'")
    need(cfg.logger.checkpoint_interval >= 1, "logger.checkpoint_interval", "must be >= 1")
    need(not cfg.env.mix or cfg.stage == "imitation", "env.mix", "is for imitation only (PPO learns on-policy)")
    need(not cfg.env.mix or cfg.buffer.capacity > 0, "env.mix", "needs buffer.capacity > 0 (a buffer per size)")
    if cfg.env.mix:
        from swarm_rl.trainers.mix import mix_configs

        mix_configs(cfg)
    if cfg.curriculum:  # every phase's config checked before anything trains
        from swarm_rl.trainers.curriculum import phases

        phases(cfg)


def load_config(overrides: list[str] | None = None, *, base: dict | None = None) -> DictConfig:
    """The validated config: dataclass defaults < task YAML (or ``base``) < overrides."""
    overrides = list(overrides or [])
    for item in overrides:
        if "=" not in item:
            raise ValueError(f"override {item!r} must look like key=value (e.g. seed=3)")
    try:
        cli = OmegaConf.from_dotlist(overrides)
        schema = OmegaConf.structured(TrainConfig)
        if base is None:
            task = cli.get("task", "rendezvous")
            if task not in task_names():
                raise ValueError(f"config field task must be one of {', '.join(task_names())}, got {task!r}")
            stage = cli.get("stage", "imitation")
            if stage not in STAGES:
                raise ValueError(f"config field stage must be one of {STAGES}, got {stage!r}")
            path = get_task(task).config_path(stage)
            if path is not None:
                base = OmegaConf.load(path)
            else:  # a task without a config: the defaults, its own control laws as the baselines
                base = OmegaConf.create({"task": task, "stage": stage,
                                         "eval": {"baselines": list(get_task(task).policies)}})
        cfg = OmegaConf.merge(schema, base, cli)
        OmegaConf.resolve(cfg)
    except OmegaConfBaseException as error:
        field_name = getattr(error, "full_key", None) or "?"
        message = str(getattr(error, "msg", None) or error).split("\n")[0]
        raise ValueError(f"invalid config field {field_name}: {message}{_valid_keys(field_name)}") from None
    _check(cfg)
    return cfg


def training_env_options(cfg: DictConfig) -> dict:
    """The options of the training env that evaluation envs do not take (``env.patch_of``,
    ``env.start``, ``env.goal_hold``, ``env.shield_labels``), each only where it differs from the default (so that
    older configs build the env as before)."""
    starts = {"patch_of": cfg.env.patch_of} if cfg.env.patch_of else {}
    if cfg.env.start != "disc":
        starts["start"] = cfg.env.start
    if cfg.env.goal_hold:
        starts["goal_hold"] = cfg.env.goal_hold
    if cfg.env.shield_labels:
        starts["shield_labels"] = True
    return starts


def observation_options(cfg: DictConfig) -> dict:
    """The env arguments that shape the observation (``env.observe``), for the training env
    and every evaluation of the run alike; empty for the task's own observation."""
    return {"observe": list(cfg.env.observe)} if cfg.env.observe else {}


def training_params(cfg: DictConfig) -> dict:
    """``env.params`` of a training env, its graph in the dense layout: the replay buffer and
    PPO's segments store the ``[K, K]`` neighbour bins, whose shape does not change, where the
    sparse layout's lists change width from step to step (evaluation may use either layout)."""
    params = OmegaConf.to_container(cfg.env.params)  # plain containers: collection workers rebuild envs from it
    layout = params.get("neighbours", "dense")
    if layout != "dense":
        raise ValueError(f"env.params.neighbours: training needs the dense layout, got {layout!r}")
    return {**params, "neighbours": "dense"}
