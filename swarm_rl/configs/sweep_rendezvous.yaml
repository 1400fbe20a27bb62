# Communication-size sweep (swarm-rl reproduce, section comm_sweep): the rendezvous default
# with the paper's summed inflow (aggregate: sum, so n = 2 gives a 2-channel inflow for the
# intent-vector analysis) and a reduced budget (250 batches instead of 1500), since the sweep
# trains 7 sizes x 3 seeds. comm_size and seed are set per run.
task: rendezvous
seed: 0
comm_size: 2
env:
  num_agents: 10
  num_envs: 10
model:
  hidden: [32, 32]
  aggregate: sum
  input_norm: normalized
loss:
  segment_length: 6
buffer:
  capacity: 8000
  batch_size: 32
collector:
  steps_per_batch: 48
  beta: 0.0
  workers: 1  # the shipped members were collected by one process; runs of a sweep share the cores
train:
  iterations: 250
  lr: 3.0e-3
eval:
  interval: 0
  agents: [10]
  final_agents: [10]
  final_trials: 5
  baselines: []
logger:
  backend: none
  checkpoint_interval: 100
