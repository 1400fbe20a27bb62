# The communication-size sweep of `swarm-rl reproduce` (section comm_sweep; paper Fig. res3):
# 7 message sizes x 3 training seeds of configs/sweep_rendezvous.yaml (summed inflow,
# 250 batches each), 21 runs.
#   swarm-rl sweep swarm_rl/configs/sweeps/comm_size.yaml --out runs/comm_size
# Each run folder's policy.pt is the policy file that reproduce reads from
# checkpoints/sweep/rendezvous_n<n>_seed<seed>.pt.
base: ../sweep_rendezvous.yaml
axes:
  seed: [0, 1, 2]
  comm_size: [0, 1, 2, 3, 5, 10, 25]
name: n{comm_size}_seed{seed}
