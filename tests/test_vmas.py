"""VMAS interop: the learned policy drives VMAS agents exactly as it drives the package's env."""

import runpy
import sys

import pytest
import torch
from torchrl.envs.utils import check_env_specs, step_mdp

from swarm_rl import keys
from swarm_rl.tasks import RendezvousEnv
from swarm_rl.evaluation.policies import load_learned_policy

pytest.importorskip("vmas")
from swarm_rl.interop.vmas import BIN_COUNTS, POSITION, make_vmas_rendezvous, vmas_observe, vmas_policy  # noqa: E402

CHECKPOINT = "checkpoints/rendezvous_n25.pt"
COUNTS_ONLY = "checkpoints/rendezvous_n25_k20.pt"  # a policy of the bin counts alone


def test_vmas_env_with_the_transforms_passes_check_env_specs():
    env = make_vmas_rendezvous(num_agents=5, num_envs=3, seed=0, expert_labels=True)
    check_env_specs(env)
    td = env.reset()
    assert td[keys.NEIGHBOUR_BINS].shape == (3, 5, 5)
    assert env.action_spec[keys.ACTION].shape == (3, 5)


def test_vmas_rollouts_round_trip_through_a_replay_buffer():
    from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

    env = make_vmas_rendezvous(num_agents=4, num_envs=2, seed=0, expert_labels=True, observe=vmas_observe(CHECKPOINT))
    td = env.rollout(3, vmas_policy(CHECKPOINT), break_when_any_done=False).reshape(-1)
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(20), batch_size=4)
    buffer.extend(td)
    stored = buffer[torch.arange(len(td))]
    for key in (keys.ACTION, keys.NEIGHBOUR_BINS, keys.EXPERT_ACTION, POSITION):
        assert torch.equal(stored.get(key), td.get(key)), key


@pytest.mark.parametrize("checkpoint", [CHECKPOINT, COUNTS_ONLY], ids=["shipped", "counts_only"])
def test_learned_policy_moves_vmas_agents_like_the_package_env(checkpoint):
    observe = vmas_observe(checkpoint)
    assert (checkpoint == COUNTS_ONLY) == (observe == [])
    vmas_env = make_vmas_rendezvous(num_agents=6, num_envs=3, seed=1, observe=observe)
    ours = RendezvousEnv(num_agents=6, batch_size=[3], seed=1, expert_labels=False, observe=observe)
    td_vmas = vmas_env.reset()
    td_ours = ours.reset(ours.reset().set(keys.POSITIONS, td_vmas[POSITION].clone()), set_state=True)
    policy_vmas, policy_ours = vmas_policy(checkpoint), load_learned_policy(checkpoint, ours)
    with torch.no_grad():
        for _ in range(8):
            td_vmas, td_ours = policy_vmas(td_vmas), policy_ours(td_ours)
            torch.testing.assert_close(td_vmas[BIN_COUNTS], td_ours[keys.OBSERVATION], atol=0, rtol=0)
            assert torch.equal(td_vmas[keys.ACTION], td_ours[keys.ACTION])
            td_vmas, td_ours = step_mdp(vmas_env.step(td_vmas)), step_mdp(ours.step(td_ours))
            torch.testing.assert_close(td_vmas[POSITION], td_ours[keys.POSITIONS], atol=1e-5, rtol=0)


def test_example_script_reaches_rendezvous_on_vmas(monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", ["vmas_rendezvous.py", "--agents", "8", "--envs", "3", "--steps", "80"])
    runpy.run_path("examples/vmas_rendezvous.py", run_name="__main__")
    out = capsys.readouterr().out
    assert "3/3 swarms met" in out


def test_a_policy_reading_blocks_on_an_env_without_them_is_a_clear_error():
    assert vmas_observe(CHECKPOINT)
    env = make_vmas_rendezvous(num_agents=4, num_envs=1, seed=0)  # the bin counts alone
    with pytest.raises(ValueError, match="entries per agent but the policy reads"):
        vmas_policy(CHECKPOINT)(env.reset())
