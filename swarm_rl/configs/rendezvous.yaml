# Imitation (DAgger) of the SEC expert on rendezvous; paper section 6.1 sizes.
# Every field is documented in swarm_rl/trainers/config.py.
task: rendezvous
seed: 0
comm_size: 25
env:
  num_agents: 10
  num_envs: 10
model:
  hidden: [32, 32]
  aggregate: sum
  input_norm: normalized
loss:
  segment_length: 6
collector:
  steps_per_batch: 48
  beta: 0.0
train:
  iterations: 400
  lr: 3.0e-3
eval:
  agents: [10]
  final_agents: [10, 20, 50, 100]
  baselines: [centralized, circumcenter]
