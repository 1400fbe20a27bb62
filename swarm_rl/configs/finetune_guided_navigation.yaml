# PPO fine-tuning of the imitation policy on guided navigation (stage=finetune); the
# network's architecture comes from the init checkpoint. Reward: -1 per step until every
# agent is within eps of the goal. init=none trains the same architecture (the imitation
# config's) from a random start.
# Every field is documented in swarm_rl/trainers/fields.py.
task: guided_navigation
stage: finetune
init: checkpoints/guided_navigation_n25.pt
seed: 0
comm_size: 25
env:
  num_agents: 10
  num_envs: 10
  params:
    step_penalty: 1.0
model:
  hidden: [64, 64]
  aggregate: concat
  input_norm: normalized
loss:
  segment_length: 6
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
  critic_warmup: 20
  critic_lr: 1.0e-3
train:
  iterations: 300
  lr: 1.0e-4
eval:
  interval: 50
  agents: [10]
  final_agents: [10, 50, 100]
  baselines: []
logger:
  out_dir: runs/finetune_${task}_seed${seed}
