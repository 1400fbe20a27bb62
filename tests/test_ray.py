"""The Ray backend against a local Ray cluster that the test starts on 127.0.0.1 and stops."""

import pytest
import torch

from swarm_rl.trainers.config import load_config
from swarm_rl.trainers.dagger import train

ray = pytest.importorskip("ray")

TINY = [
    "env.num_agents=3", "env.num_envs=4",
    "collector.prefetch=false", "collector.steps_per_batch=6", "loss.segment_length=3",
    "model.hidden=[16,16]", "comm_size=4", "eval.interval=0", "eval.final_agents=[3]", "eval.final_trials=2",
    "eval.baselines=[]", "logger.backend=none", "collector.workers=2", "train.iterations=3",
    "collector.beta=1.0", "collector.beta_decay=0.5",
]


@pytest.fixture
def local_ray():
    context = ray.init(address="local", num_cpus=2, include_dashboard=False, _node_ip_address="127.0.0.1",
                       log_to_driver=False)
    yield context.address_info["address"]
    ray.shutdown()


@pytest.mark.slow
def test_ray_workers_train_exactly_as_the_local_workers(tmp_path, local_ray):
    remote = train(load_config([*TINY, "collector.backend=ray", f"collector.ray_address={local_ray}",
                                f"logger.out_dir={tmp_path / 'ray'}"]), progress=False)
    assert ray.is_initialized()  # the run leaves the cluster it joined running
    local = train(load_config([*TINY, f"logger.out_dir={tmp_path / 'local'}"]), progress=False)
    assert [m["collect/beta"] for m in remote["history"]] == [1.0, 0.5, 0.25]
    assert [m["train/loss"] for m in remote["history"]] == [m["train/loss"] for m in local["history"]]
    for x, y in zip(remote["net"].state_dict().values(), local["net"].state_dict().values(), strict=True):
        assert torch.equal(x, y)
