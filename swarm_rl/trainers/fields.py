"""The training config's fields: one dataclass per section, each field with its default and,
in the comment beside or above it, its meaning (``swarm-rl train --schema`` prints those
comments: they are the documentation). :mod:`swarm_rl.trainers.config` loads and checks a
config against them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional

STAGES = ("imitation", "finetune")
LR_SCHEDULES = ("constant", "cosine")


@dataclass
class EnvSection:
    num_agents: int = 10  # K during training
    num_envs: int = 10  # swarms simulated in parallel (the paper's n_batch)
    params: dict = field(default_factory=dict)  # further task parameters, e.g. {horizon: 300}
    # training starts (tasks with starts, e.g. rendezvous): 0 = uniform in the K-agent disc; M > num_agents =
    # random connected patches of an M-agent swarm at the same density. Evaluation always
    # starts from the disc.
    patch_of: int = 0
    # shape family of the training starts (tasks with starts; of the M-agent pool with
    # patch_of): "disc" (the paper's), "mixed" (a family drawn per swarm), one of
    # swarm_rl.envs.starts.START_FAMILIES, or these joined by "+" (a family drawn per swarm
    # among those listed: "mixed+line" draws the line twice as often as the others), all at
    # the disc's density
    start: str = "disc"
    # training episodes end once the goal has held this many more steps (0: when it first
    # holds, the paper's); evaluation keeps the paper's goal time
    goal_hold: int = 0
    # further observation blocks (swarm_rl.core.blocks.BLOCKS): "agent_ranges" (how far the
    # farthest neighbour in each bin is), "previous_action" (the agent's last action), or the
    # task's own (particle assignment: "target_ranges", "kept_targets"); the
    # checkpoint records them and evaluations of it build their envs with them
    observe: list = field(default_factory=list)
    # label with the expert's actions as filtered by the connectivity shield (the allowed
    # action nearest the expert's), so that the policy learns to keep its links itself
    shield_labels: bool = False
    # imitation: further training swarms collected beside these every batch, each a map of
    # num_agents, num_envs, start, patch_of (e.g. [{num_agents: 50, num_envs: 20, start:
    # mixed}]); every update averages the loss over a segment batch of each (mix.py)
    mix: list = field(default_factory=list)


@dataclass
class ModelSection:
    hidden: list = field(default_factory=lambda: [32, 32])  # hidden layer widths
    aggregate: str = "sum"  # "sum": summed per-bin inflow (paper, rendezvous); "concat": all P
    input_norm: str = "normalized"  # "normalized" (occupancy + fraction per bin) or "raw" counts
    self_messages: bool = False  # agents also receive their own bin-0 message


@dataclass
class CollectorSection:
    steps_per_batch: int = 48  # steps per swarm in one collector batch; each batch starts from resets
    beta: float = 0.0  # probability that the expert's action is executed (per swarm and step)
    beta_decay: float = 1.0  # beta is multiplied by this after every batch
    # the learner's actions while collecting: "random" (sampled from its distribution, the
    # paper's DAgger) or "deterministic" (its most likely action, what evaluate and a robot
    # run, so DAgger labels the states where the deployed policy goes wrong, e.g. a swarm that
    # stopped short of covering every target). PPO needs "random". (trainers/collect.py)
    exploration: str = "random"
    # collection processes: 1 (default); "auto" = every available core (at most
    # env.num_envs). Worker processes (W > 1, or prefetch) split the env.num_envs swarms over
    # W workers (10 over 2: 5 + 5) with the same steps_per_batch, so the training budget is
    # unchanged, and reseed the workers before every batch from (seed, batch): a W-worker run
    # repeats exactly with the same W and resumes exactly, but its starts and sampled actions
    # differ from those of another W (so "auto" trains another policy on a machine with
    # another core count). A resumed run keeps its checkpoint's W. (trainers/collect.py)
    workers: Any = 1
    # DAgger: the collection workers (collector.workers processes, 1 included) collect the
    # next batch while the trainer updates on this one, so both run at once on two cores;
    # that batch is collected by the weights before the update (one batch stale, which
    # DAgger's expert labels do not mind). The CPU and the local backend only; PPO, which
    # learns on-policy, never prefetches. (trainers/collect.py)
    prefetch: bool = False
    backend: str = "local"  # "local" (processes on this machine) or "ray" (torchrl's RayCollector)
    # backend=ray: the Ray cluster to join (e.g. "127.0.0.1:6379"); null = the one this
    # process already runs, else a new local one on 127.0.0.1 with collector.workers CPUs
    ray_address: Optional[str] = None


@dataclass
class BufferSection:
    capacity: int = 0  # segments kept for DAgger aggregation; 0 = learn from the latest batch only
    batch_size: int = 10  # segments per update when aggregating
    # updates per collector batch when aggregating, each on batch_size segments drawn from the
    # buffer; 0: collector.steps_per_batch / loss.segment_length (one per l steps, as without it)
    updates: int = 0


@dataclass
class LossSection:
    segment_length: int = 6  # l: steps back-propagated through the messages
    # weight of the cross-entropy terms whose expert label is "hold" (action 0), the others'
    # being 1; below 1 a policy unsure whether to hold or move moves (objectives/imitation.py)
    hold_weight: float = 1.0
    # weight of the link-keeping term, -log of the probability the policy gives the actions
    # that keep every visibility link (needs env.shield_labels); 0: the cross-entropy alone
    keep_links: float = 0.0


@dataclass
class PPOSection:  # stage=finetune only
    epochs: int = 4  # passes over each collector batch's segments
    minibatch_size: int = 20  # segments per PPO update
    clip_epsilon: float = 0.2  # ClipPPOLoss's ratio clipping
    gamma: float = 0.99  # discount
    lmbda: float = 0.95  # GAE's trace parameter
    entropy_coef: float = 0.0  # weight of the entropy bonus
    critic_coef: float = 1.0  # weight of the critic's (smooth L1) loss
    kl_coef: float = 0.0  # weight of KL(init policy || policy); no term with init=none
    critic_hidden: list = field(default_factory=lambda: [128, 128])  # centralized critic widths
    critic_lr: float = 1e-3  # Adam learning rate of the critic
    critic_warmup: int = 0  # first batches in which only the critic learns (the policy is frozen)


@dataclass
class TrainSection:
    iterations: int = 400  # collector batches
    lr: float = 3e-3  # Adam learning rate
    # DAgger: "constant" (lr throughout) or "cosine" (from lr at the first batch down to 0
    # after the last, torch's CosineAnnealingLR stepped once a batch)
    lr_schedule: str = "constant"
    grad_clip: float = 1.0  # max gradient norm
    threads: int = 1  # torch threads


@dataclass
class EvalSection:
    interval: int = 50  # batches between evaluations (0: none during training)
    agents: list = field(default_factory=lambda: [10])  # K during training-time evaluation
    trials: int = 10  # episodes per K during training
    final_agents: list = field(default_factory=lambda: [10, 20, 50, 100])  # K of the final table ([]: none)
    final_trials: int = 25  # episodes per K of the final table
    baselines: list = field(default_factory=lambda: ["centralized", "circumcenter"])  # laws beside it in every table
    seed: int = 1000  # seed of evaluation initial states (distinct from training seeds)
    # processes of the final table's (policy, K) cells: "auto" = every available core; its
    # rows are those of 1, bit for bit (the periodic evaluations always run in-process)
    workers: Any = "auto"
    # the final table also runs the learned policy behind the connectivity shield
    # ("shield:learned", swarm_rl/deploy/shield.py: no visibility link of the start breaks)
    shield: bool = False
    # ... and behind the task's guard ("guard:learned", or "shield:guard:learned" with
    # shield; swarm_rl/deploy/guard.py: no agent holds where its own view shows work left)
    guard: bool = False


@dataclass
class LoggerSection:
    backend: str = "csv"  # "csv", "tensorboard" or "none"
    out_dir: str = "runs/${task}_n${comm_size}_seed${seed}"  # run folder: logs and checkpoints
    checkpoint_interval: int = 50  # batches between checkpoints


@dataclass
class TrainConfig:
    task: str = "rendezvous"  # a registered task (swarm-rl tasks); its YAML gives the defaults below
    stage: str = "imitation"  # "imitation" (DAgger, dagger.py) or "finetune" (PPO, finetune_ppo.py)
    # the policy checkpoint to start from (its architecture and observation blocks replace
    # comm_size, model.* and env.observe), or "none" (random init); imitation: a curriculum
    # stage (a K = 10 policy trained further on larger swarms); finetune: the imitation policy
    init: str = "none"
    seed: int = 0  # seed of the initial weights, the training starts and the sampled actions
    # torch device of the environment, the policy, the collector, the losses and the runs'
    # evaluations: "cpu" (default), "cuda", "cuda:N" or "mps"; one that this machine lacks
    # is an error. Initial weights, fault draws and the replay buffer's sampling use the CPU
    # generator on every device; the env's starts are drawn by a generator on the device.
    device: str = "cpu"
    comm_size: int = 25  # message size n; 0 = no communication
    env: EnvSection = field(default_factory=EnvSection)
    model: ModelSection = field(default_factory=ModelSection)
    collector: CollectorSection = field(default_factory=CollectorSection)
    buffer: BufferSection = field(default_factory=BufferSection)
    loss: LossSection = field(default_factory=LossSection)
    ppo: PPOSection = field(default_factory=PPOSection)
    train: TrainSection = field(default_factory=TrainSection)
    eval: EvalSection = field(default_factory=EvalSection)
    logger: LoggerSection = field(default_factory=LoggerSection)
    # phases trained after this config, each from the policy the one before left: a list of
    # override maps, e.g. [{env.num_agents: 50, env.start: mixed, train.iterations: 50}];
    # the last phase writes logger.out_dir, the others logger.out_dir/phase<i> (curriculum.py)
    curriculum: list = field(default_factory=list)
