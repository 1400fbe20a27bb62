# Imitation (DAgger) of the SEC expert on rendezvous; paper section 6.1 sizes, except that
# the inflow is the concatenation of the per-bin means (aggregate: concat), which measured
# better than the paper's sum at K = 50 and 100 (README); aggregate: sum is the paper's.
# DAgger aggregation (buffer) also measured better than learning from the latest batch only.
# Training still runs K = 10 swarms, but each starts as a random connected patch of a
# 100-agent swarm (env.patch_of: 100, same density) instead of a 10-agent disc: the
# policy then meets, at K = 10, the shapes that parts of a large swarm have, which measured
# 96-98% at K = 100 against 38-78% for disc starts (README). patch_of: 0 gives the disc;
# evaluation always starts from the disc.
# Training episodes go on until the swarm has stayed met 20 more steps (env.goal_hold: 20),
# so that the policy also imitates the expert on a met swarm: trained to stop at the goal
# (goal_hold: 0), every policy met and then drove away together (hold 0% at K = 10-100,
# drift 9-23 d_lim over 300 steps); with goal_hold: 20, hold 100% with drift <= 0.12 and the
# same t_RV (README, "Controller checks").
# The final table also evaluates the policy behind the connectivity shield and the task's
# guard (eval.shield, eval.guard: shield:guard:learned, swarm_rl/experts/shield.py, guard.py),
# the way to run it on robots: alone it splits elongated, ring and large swarms, behind the
# shield none; the guard moves the agents that hold while they see a neighbour beyond eps
# (docs/guide.md, "The connectivity shield", "The guard"). Training is unchanged.
# Every field is documented in swarm_rl/trainers/config.py.
task: rendezvous
seed: 0
comm_size: 25
env:
  num_agents: 10
  num_envs: 10
  patch_of: 100
  goal_hold: 20
model:
  hidden: [32, 32]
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
  baselines: [centralized, circumcenter]
  shield: true  # the final table also runs shield:guard:learned (no visibility link of the start breaks)
  guard: true  # ... and no agent holds while it sees a neighbour beyond eps (but one at their centre)
