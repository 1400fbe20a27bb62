# PPO fine-tuning of the imitation policy on particle assignment (stage=finetune); the network's
# architecture comes from the init checkpoint. Reward: -1 per step until every target is
# covered and -0.1 per pair of agents closer than 0.1 (cover_reward 0: the reward is the
# time itself). These settings (lr 3e-5, 50 critic-only batches, 250 batches) made
# checkpoints/particle_assignment_n25_ppo.pt; docs/experiments.md ("PPO fine-tuning") has
# what they and an earlier setting measured.
# init=none trains the same architecture (the imitation config's) from a random start.
# Every field is documented in swarm_rl/trainers/fields.py.
task: particle_assignment
stage: finetune
init: checkpoints/particle_assignment_n25_sampled_dagger.pt  # the imitation policy these settings started from
seed: 0
comm_size: 25
env:
  num_agents: 10
  num_envs: 10
  params:
    step_penalty: 1.0
    cover_reward: 0.0
    collision_penalty: 0.1
model:
  hidden: [128, 128, 128, 128]
  aggregate: concat
  input_norm: normalized
loss:
  segment_length: 3
collector:
  steps_per_batch: 48
ppo:
  epochs: 4
  minibatch_size: 20
  clip_epsilon: 0.1
  gamma: 0.99
  lmbda: 0.95
  entropy_coef: 0.0
  kl_coef: 0.1
  critic_warmup: 50
  critic_lr: 1.0e-3
train:
  iterations: 250
  lr: 3.0e-5
eval:
  interval: 50
  agents: [10]
  final_agents: [5, 10, 20]
  baselines: []
logger:
  out_dir: runs/finetune_${task}_seed${seed}
