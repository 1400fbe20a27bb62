# Imitation (DAgger) of the guided-navigation expert (swarm_rl/tasks/guided_navigation.py):
# K = 10 agents, 2 of them informed, must all reach a goal two start radii from the
# centroid. The rendezvous config's choices (patch starts of a 100-agent swarm, DAgger
# aggregation, episodes that go on 20 steps past the goal) for the same reasons: the
# policy meets at K = 10 the shapes that parts of a large swarm have, and learns to stay.
# Every field is documented in swarm_rl/trainers/fields.py.
task: guided_navigation
seed: 0
comm_size: 25
env:
  num_agents: 10
  num_envs: 10
  patch_of: 100
  goal_hold: 20
model:
  hidden: [64, 64]
  aggregate: concat
  input_norm: normalized
loss:
  segment_length: 6
buffer:
  capacity: 8000
  batch_size: 32
collector:
  steps_per_batch: 48
  beta: 0.0
train:
  iterations: 1500
  lr: 3.0e-3
eval:
  interval: 250
  agents: [10]
  final_agents: [10, 20, 50, 100]
  baselines: [centralized, local]
  shield: false
