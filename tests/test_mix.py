"""Training on several swarm sizes at once: a buffer per size, every update over each."""

import pytest
import torch

from swarm_rl.cli import main as cli
from swarm_rl.io import checkpoint as ckpt
from swarm_rl.trainers.config import load_config
from swarm_rl.trainers.dagger import train
from swarm_rl.trainers.mix import mix_configs, mix_seed
from swarm_rl.trainers.replay import PackedReplayBuffer

TINY = [
    "env.num_agents=3", "env.num_envs=4", "collector.steps_per_batch=12", "loss.segment_length=3",
    "model.hidden=[16,16]", "comm_size=4", "eval.interval=0", "eval.final_agents=[3]",
    "eval.final_trials=2", "eval.baselines=[]", "logger.backend=none", "collector.workers=1",
    "env.params={horizon: 40}", "eval.workers=1", "buffer.capacity=40", "buffer.batch_size=4",
    "buffer.updates=2", "curriculum=[]",
]
MIX = "env.mix=[{num_agents: 6, num_envs: 2, start: mixed, patch_of: 0}]"


def _weights(net):
    return [p.detach().clone() for p in net.parameters()]


def test_a_mixed_entry_is_the_runs_config_with_its_env_fields():
    cfg = load_config([*TINY, MIX])
    (mixed,) = mix_configs(cfg)
    assert (mixed.env.num_agents, mixed.env.num_envs, mixed.env.start, mixed.env.patch_of) == (6, 2, "mixed", 0)
    assert mixed.env.mix == [] and mixed.comm_size == cfg.comm_size and mixed.env.observe == cfg.env.observe
    assert mix_seed(0, 0) != mix_seed(0, 1) != mix_seed(1, 0)


@pytest.mark.parametrize("prefetch", ["collector.prefetch=false", "collector.prefetch=true"])
def test_each_batch_fills_a_buffer_of_the_mixed_size_that_the_checkpoint_keeps(tmp_path, prefetch):
    cfg = load_config([*TINY, MIX, prefetch, "train.iterations=2", f"logger.out_dir={tmp_path}"])
    assert len(train(cfg, progress=False)["history"]) == 2
    (mixed,) = ckpt.load(tmp_path / "checkpoint.pt")["mix"]
    buffer = PackedReplayBuffer(capacity=40, batch_size=4, num_agents=6, num_bins=9)
    buffer.load_state_dict(mixed["buffer"])
    assert len(buffer) == 2 * 2 * (12 // 3)  # 2 batches of 2 swarms of 4 segments
    assert buffer.sample()["agents", "observation"].shape[:3] == (4, 3, 6)  # [N, l, K] of the mixed size


def test_the_updates_learn_from_the_mixed_size(tmp_path):
    """The update code is the same with and without prefetching; the buffers differ (above)."""
    args = [*TINY, "collector.prefetch=false", "train.iterations=2"]
    mixed = train(load_config([*args, MIX, f"logger.out_dir={tmp_path / 'mixed'}"]), progress=False)
    plain = train(load_config([*args, f"logger.out_dir={tmp_path / 'plain'}"]), progress=False)
    assert any(not torch.equal(a, b) for a, b in zip(_weights(mixed["net"]), _weights(plain["net"]), strict=True))


@pytest.mark.slow
@pytest.mark.parametrize("prefetch", ["collector.prefetch=false", "collector.prefetch=true"])
def test_a_killed_mixed_run_resumes_exactly_and_only_with_its_collection(tmp_path, train_until_killed, prefetch):
    """With prefetching, every collection has a batch in flight at each checkpoint: the resumed
    run collects those again, from the weights the checkpoint says were sent."""
    args = [*TINY, MIX, prefetch, "train.iterations=8", "logger.checkpoint_interval=1"]
    straight = train(load_config([*args, f"logger.out_dir={tmp_path / 'straight'}"]), progress=False)["net"]
    killed = tmp_path / "killed"
    stopped_at = train_until_killed([*args, f"logger.out_dir={killed}"], killed, iterations=8)
    prefetching = prefetch.endswith("true")
    assert (ckpt.load(killed / "checkpoint.pt")["collector_policy"] is not None) == prefetching
    if prefetching:
        with pytest.raises(ValueError, match="collector.prefetch"):
            train(load_config([*TINY, MIX, "collector.prefetch=false", "train.iterations=9",
                               f"logger.out_dir={killed}"]), resume=True, progress=False)
    resumed = train(load_config([*args, f"logger.out_dir={killed}"]), resume=True, progress=False)
    assert len(resumed["history"]) == 8 - stopped_at
    for a, b in zip(_weights(straight), _weights(resumed["net"]), strict=True):
        assert torch.equal(a, b)


def test_resuming_with_another_mix_is_refused(tmp_path):
    train(load_config([*TINY, MIX, "collector.prefetch=false", "train.iterations=1", f"logger.out_dir={tmp_path}"]),
          progress=False)
    with pytest.raises(ValueError, match="env.mix"):
        train(load_config([*TINY, "collector.prefetch=false", "train.iterations=2", f"logger.out_dir={tmp_path}"]),
              resume=True, progress=False)


@pytest.mark.parametrize(("entry", "named"), [
    ("env.mix=[{num_agents: 0}]", "env.mix[0]: config field env.num_agents"),
    ("env.mix=[{lr: 1}]", "env.mix[0] may set num_agents, num_envs, start, patch_of, not lr"),
    ("env.mix=[7]", "env.mix[0] must be a map"),
])
def test_a_bad_mix_entry_is_a_one_line_error_naming_it(entry, named, tmp_path, capsys):
    assert cli(["train", *TINY, f"logger.out_dir={tmp_path}", entry]) == 2
    err = capsys.readouterr().err.strip()
    assert named in err and len(err.splitlines()) == 1


def test_mixing_needs_a_buffer_and_imitation(capsys):
    assert cli(["train", *TINY, MIX, "buffer.capacity=0"]) == 2
    assert "needs buffer.capacity > 0" in capsys.readouterr().err
    assert cli(["train", "stage=finetune", MIX]) == 2
    assert "imitation only" in capsys.readouterr().err
