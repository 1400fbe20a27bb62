"""Collection alone: does splitting the swarms over workers shorten a batch?

    python benchmarks/collection_split.py          # one process: 10 vs 5 swarms; 1 vs 2 workers: 10 and 160 swarms

The default rendezvous training's collection (K = 10, expert labels, patch starts of a
100-agent swarm, goal_hold 20, the n = 25 concat network, 48 steps a batch) through
``swarm_rl.trainers.collect.make_collection``, one torch thread, after one warm-up batch:
seconds per batch, (1) in one process with 10 and with 5 swarms (what one of 2 workers
simulates), twice each, (2) with 1 and 2 workers at 10 and 160 swarms.
"""

from __future__ import annotations

import time

from swarm_rl import allocator, numerics

numerics.pin()
allocator.keep_freed_memory()  # as the CLI does

import torch  # noqa: E402
from tensordict.nn import TensorDictSequential  # noqa: E402

from swarm_rl.tasks import make_env  # noqa: E402
from swarm_rl.modules.mixture import ExpertMixture  # noqa: E402
from swarm_rl.modules.policy import DistributedPolicyNet, make_actor  # noqa: E402
from swarm_rl.trainers.collect import make_collection  # noqa: E402

KW = dict(expert_labels=True, patch_of=100, goal_hold=20)


def seconds_per_batch(num_envs: int, workers: int, batches: int) -> float:
    base = make_env("rendezvous", num_agents=10, batch_size=[num_envs], seed=0, **KW)
    net = DistributedPolicyNet(obs_dim=base.observation_dim, num_bins=base.num_bins, comm_size=25, aggregate="concat")
    collection = make_collection(base_env=base, env_kwargs=KW, inflow_shape=net.inflow_shape,
                                 policy=TensorDictSequential(make_actor(net), ExpertMixture(0.0)), steps=48, seed=0,
                                 workers=workers)
    collection.batch(0)
    t0 = time.perf_counter()
    for i in range(1, batches + 1):
        collection.batch(i)
    collection.shutdown()
    return (time.perf_counter() - t0) / batches


if __name__ == "__main__":
    torch.set_num_threads(1)
    one = {e: [seconds_per_batch(e, 1, 10) for _ in range(2)] for e in (10, 5)}
    print(f"one process, s/batch: 10 swarms {one[10]}, 5 swarms {one[5]}, ratio {min(one[5]) / min(one[10]):.2f}")
    for e in (10, 160):
        w1, w2 = seconds_per_batch(e, 1, 6), seconds_per_batch(e, 2, 6)
        print(f"num_envs={e}: s/batch W=1 {w1:.3f}, W=2 {w2:.3f}, ratio {w2 / w1:.2f}", flush=True)
