# Imitation (DAgger) of the guided-navigation expert (swarm_rl/tasks/guided_navigation.py):
# K = 10 agents, 2 of them informed, must all reach a goal two start radii from the
# centroid. The rendezvous config's choices for the same reasons:
# - env.patch_of: 100 starts each K = 10 training swarm as a random connected patch of a
#   100-agent swarm, so the policy meets the shapes that parts of a large swarm have;
#   env.goal_hold: 20 runs an episode 20 steps past the goal, so it learns to stay.
# - 100 swarms a step in 150 batches of 48 steps, 16 updates of 64 segments each, the next
#   batch collected in a worker process during the update (collector.prefetch).
# - env.observe adds how far the farthest neighbour in each bin is and the agent's own last
#   action to its observation: an agent sees which neighbours are about to leave its sight,
#   which keeps the swarm (and the goal's information) together on the way.
# - curriculum: a second phase of 50 batches from the first phase's policy, at a lower
#   learning rate, with K = 50 swarms collected beside the K = 10 ones and both in every
#   update: the goal must then travel over more hops (docs/experiments.md: guided
#   navigation, a phase on larger swarms). The first phase's run folder is phase0.
# Every field is documented in swarm_rl/trainers/fields.py.
task: guided_navigation
seed: 0
comm_size: 25
env:
  num_agents: 10
  num_envs: 100
  patch_of: 100
  goal_hold: 20
  observe: [agent_ranges, previous_action]
model:
  hidden: [64, 64]
  aggregate: concat
  input_norm: normalized
loss:
  segment_length: 6
buffer:
  capacity: 8000
  batch_size: 64
  updates: 16
collector:
  steps_per_batch: 48
  beta: 0.0
  prefetch: true
train:
  iterations: 150
  lr: 3.0e-3
eval:
  interval: 25
  agents: [10]
  final_agents: [10, 20, 50, 100]
  baselines: [centralized, local]
  shield: false
curriculum:
  - {env.mix: [{num_agents: 50, num_envs: 20, patch_of: 0}], train.iterations: 50, train.lr: 1.0e-3}
