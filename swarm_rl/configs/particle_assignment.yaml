# Imitation (DAgger) of the bottleneck-assignment expert; paper section 6.1 sizes.
# Every field is documented in swarm_rl/trainers/config.py.
task: particle_assignment
seed: 0
comm_size: 25
env:
  num_agents: 10
  num_envs: 10
model:
  hidden: [128, 128, 128, 128]
  aggregate: concat
  input_norm: normalized
loss:
  segment_length: 3
collector:
  steps_per_batch: 48
  beta: 0.0
train:
  iterations: 1500
  lr: 1.0e-3
eval:
  interval: 250
  agents: [10]
  final_agents: [2, 5, 10, 15, 20]
  baselines: [centralized]
