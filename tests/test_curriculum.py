"""A run in phases: each curriculum entry trains on from the policy the phase before left."""

import pytest
import torch

from swarm_rl.cli import main as cli
from swarm_rl.io import checkpoint as ckpt
from swarm_rl.trainers import train
from swarm_rl.trainers.config import load_config
from swarm_rl.trainers.curriculum import phases

TINY = [
    "env.num_agents=3", "env.num_envs=4", "collector.steps_per_batch=12", "loss.segment_length=3", "buffer.updates=4",
    "model.hidden=[16,16]", "comm_size=4", "eval.interval=0", "eval.final_agents=[3]",
    "eval.final_trials=2", "eval.baselines=[centralized]", "logger.backend=none", "collector.workers=1",
    "collector.prefetch=false", "env.params={horizon: 40}", "eval.workers=1", "train.iterations=1",
]
LARGER = "curriculum=[{env.num_agents: 5, env.start: mixed, env.patch_of: 0, train.iterations: 2, train.lr: 1.0e-3}]"


def test_phases_train_in_order_each_from_the_policy_before(tmp_path):
    cfg = load_config([*TINY, f"logger.out_dir={tmp_path}", LARGER])
    first, last = phases(cfg)
    assert first.env.num_agents == 3 and first.init == "none" and list(first.eval.final_agents) == []
    assert str(first.logger.out_dir) == str(tmp_path / "phase0")
    assert last.env.num_agents == 5 and last.env.start == "mixed" and last.train.lr == 1e-3
    assert last.init == str(tmp_path / "phase0" / "policy.pt") and last.logger.out_dir == str(tmp_path)
    assert list(last.eval.final_agents) == [3] and last.curriculum == []
    result = train(cfg, progress=False)
    assert len(result["history"]) == 2 and result["rows"]  # the last phase's batches and table
    assert not (tmp_path / "phase0" / "eval").exists()  # only the last phase's table
    earlier = ckpt.build_net(ckpt.load(tmp_path / "phase0" / "policy.pt"))
    final = ckpt.load(tmp_path / "policy.pt")
    assert final["config"]["env"]["num_agents"] == 5 and final["config"]["init"].endswith("phase0/policy.pt")
    assert any(not torch.equal(a, b) for a, b in zip(earlier.state_dict().values(),
                                                      ckpt.build_net(final).state_dict().values(), strict=True))


def test_resume_skips_the_finished_phases_and_continues_the_last(tmp_path, monkeypatch):
    cfg = load_config([*TINY, f"logger.out_dir={tmp_path}", LARGER])
    train(cfg, progress=False)
    before = (tmp_path / "phase0" / "policy.pt").stat().st_mtime_ns
    trained = []
    from swarm_rl.trainers import dagger

    real = dagger.train
    monkeypatch.setattr(dagger, "train", lambda c, **k: trained.append((c.logger.out_dir, k["resume"])) or real(c, **k))
    train(cfg, resume=True, progress=False)
    assert trained == [(str(tmp_path), True)]  # phase 0 finished: skipped; the last resumed (finished: no batch)
    assert (tmp_path / "phase0" / "policy.pt").stat().st_mtime_ns == before


@pytest.mark.parametrize(("entry", "named"), [
    ("curriculum=[{env.num_agents: 0}]", "curriculum[0]: config field env.num_agents"),
    ("curriculum=[{env.nope: 1}]", "curriculum[0]: invalid config field env.nope"),
    ("curriculum=[{init: x.pt}]", "curriculum[0] may not set init"),
    ("curriculum=[5]", "curriculum[0] must be a map of overrides"),
])
def test_a_bad_curriculum_entry_is_a_one_line_error_naming_it(entry, named, tmp_path, capsys):
    assert cli(["train", *TINY, f"logger.out_dir={tmp_path}", entry]) == 2
    err = capsys.readouterr().err.strip()
    assert named in err and len(err.splitlines()) == 1
    assert not any(tmp_path.iterdir())  # refused before anything trained
