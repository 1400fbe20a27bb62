# Imitation (DAgger) of the bottleneck-assignment expert; paper section 6.1 sizes.
# - env.observe adds the task's two blocks to each agent's observation: how far the nearest
#   uncovered target in each bin is, and which targets the agent keeps (covers with nobody
#   closer). The counts alone cannot tell a target one step away from one across the agent's
#   sight, nor whether leaving uncovers a target, which is where the policy alone stopped
#   short of covering every target (docs/experiments.md: particle assignment, what an agent
#   sees of the targets).
# - curriculum: a second phase of 60 batches from the first phase's policy, at a lower
#   learning rate, with K = 50 swarms collected beside the K = 10 ones and both in every
#   update: on a larger swarm the agents that are free to move are often out of sight of the
#   uncovered targets, and the policy learns to bring them there. The first phase's run
#   folder is phase0 inside the run's.
# - collector.prefetch: a worker process collects the next batch while the trainer updates.
# Every field is documented in swarm_rl/trainers/fields.py.
task: particle_assignment
seed: 0
comm_size: 25
env:
  num_agents: 10
  num_envs: 10
  observe: [target_ranges, kept_targets]
model:
  hidden: [128, 128, 128, 128]
  aggregate: concat
  input_norm: normalized
loss:
  segment_length: 3
  # "hold" labels weigh half: where the policy cannot tell whether to hold or to move (the
  # expert's way out of a deadlock), it moves
  hold_weight: 0.5
collector:
  steps_per_batch: 48
  beta: 0.0
  # collect with the learner's most likely action (what evaluate and a robot run), so the
  # states where it stops short of covering every target are labelled (with the DAgger
  # aggregation of the buffer; docs/experiments.md has what each measured)
  exploration: deterministic
  prefetch: true
buffer:
  capacity: 8000
  batch_size: 32
train:
  iterations: 1500
  lr: 1.0e-3
eval:
  interval: 250
  agents: [10]
  final_agents: [2, 5, 10, 15, 20, 50]
  baselines: [centralized]
  # the final table also runs guard:learned (swarm_rl/deploy/guard.py): a holding agent that
  # sees an uncovered target heads for it where it is the one to go (a free agent: no free
  # agent it sees is nearer; the nearest agent on a target: nobody it sees is nearer and no
  # free agent it sees sees it), the nearest agent on each target stays while it sees no
  # uncovered one, and a holding free agent that sees none follows a relay of uncovered
  # targets over the graph (docs/guide.md, "The guard")
  guard: true
curriculum:
  - {env.mix: [{num_agents: 50, num_envs: 10}], train.iterations: 60, train.lr: 3.0e-4}
