# Imitation (DAgger) of the SEC expert on rendezvous, with the paper's network sizes.
# - model.aggregate: concat feeds the per-bin means of the inflow (P x n values) instead of
#   their sum (the paper's; aggregate: sum).
# - env.patch_of: 100 starts each K = 10 training swarm as a random connected patch of a
#   100-agent swarm at the same density, so the policy meets the shapes that parts of a
#   large swarm have (0 gives the paper's disc; evaluation always starts from the disc).
# - env.goal_hold: 20 runs a training episode until the swarm has stayed met 20 more steps,
#   so the policy also imitates the expert on a met swarm and learns to stay there.
# - 100 swarms a step (env.num_envs) in few, large batches (75 of 48 steps, 32 updates of
#   64 segments each): a step of 100 swarms costs little more than one of 10, and
#   collector.prefetch lets a worker process collect the next batch while the trainer
#   updates on this one; with 32 updates a batch the two take about as long, so neither
#   core waits for the other.
# - env.observe adds two blocks to each agent's observation: how far the farthest neighbour
#   in each bin is (which neighbours are about to leave its sight) and its own last action
#   (its velocity follows from it); env.shield_labels has it imitate the expert as filtered
#   by the connectivity shield. Together they teach the policy to keep the swarm's links
#   itself (docs/experiments.md: what makes the policy alone keep the swarm together).
# - curriculum: a second phase of 50 batches of 10 updates from the first phase's policy,
#   at a lower learning rate, with K = 50 and K = 100 swarms of every start family (env.mix)
#   collected beside the K = 10 ones and all three in every update, and the link-keeping term
#   in the loss (loss.keep_links: the policy's probability of every action that could break a
#   link is pushed down, not only the label's raised): the policy alone then keeps more
#   elongated swarms together at K = 50-100 without slowing at K = 10 (docs/experiments.md: a
#   phase on larger swarms, keeping links in the loss, K = 100 in the phase). An update
#   costs about as much as its K = 100 segments; 10 updates a batch cost less time than 16
#   for a policy that is level with it on some evaluations and behind it on others
#   (docs/experiments.md: fewer updates in the phase). The first phase's run folder is
#   phase0 inside the run's.
# - The final table also runs the policy behind the connectivity shield and the guard
#   (eval.shield, eval.guard: the row shield:guard:learned); training is unchanged.
# docs/benchmarks.md (Training speed) has what this recipe measured; every field is documented
# in swarm_rl/trainers/fields.py and printed by `swarm-rl train --schema`.
task: rendezvous
seed: 0
comm_size: 25
env:
  num_agents: 10
  num_envs: 100
  patch_of: 100
  goal_hold: 20
  observe: [agent_ranges, previous_action]
  shield_labels: true
model:
  hidden: [32, 32]
  aggregate: concat
  input_norm: normalized
loss:
  segment_length: 6
buffer:
  capacity: 8000
  batch_size: 64
  updates: 32
collector:
  steps_per_batch: 48
  beta: 0.0
  prefetch: true
train:
  iterations: 75
  lr: 3.0e-3
eval:
  interval: 25
  agents: [10]
  final_agents: [10, 20, 50, 100]
  baselines: [centralized, circumcenter]
  shield: true
  guard: true
curriculum:
  - {env.mix: [{num_agents: 50, num_envs: 20, start: mixed, patch_of: 0},
              {num_agents: 100, num_envs: 10, start: mixed, patch_of: 0}], train.iterations: 50, buffer.updates: 10,
     train.lr: 1.0e-3, loss.keep_links: 1.0}
