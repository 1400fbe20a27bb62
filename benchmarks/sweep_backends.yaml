# The small sweep of benchmarks/sweep_backends.py: 4 runs of the communication sweep's
# config (configs/sweep_rendezvous.yaml) at 12 batches each (the real runs take 250).
base: sweep_rendezvous.yaml
overrides: [train.iterations=12]
axes:
  seed: [0, 1]
  comm_size: [0, 2]
name: n{comm_size}_seed{seed}
