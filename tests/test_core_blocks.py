"""The optional observation blocks: agent ranges, the previous action and the tasks' own."""

from __future__ import annotations

import math

import pytest
import torch
from torchrl.envs.utils import step_mdp

from swarm_rl import keys
from swarm_rl.core.blocks import RANGE_STEPS, agent_ranges, agent_ranges_of_offsets, previous_action, range_steps
from swarm_rl.tasks import RendezvousEnv
from swarm_rl.tasks import make_env
from swarm_rl.trainers.config import load_config


def test_range_steps_round_up_and_never_read_empty():
    distance = torch.tensor([0.0, 1e-9, 0.5, 0.5001, 1.0])
    assert range_steps(distance, 1.0).tolist() == [1, 1, 8, 9, RANGE_STEPS]
    assert range_steps(torch.tensor([1.0]), 2.0).tolist() == [8]


def test_agent_ranges_hold_the_farthest_neighbour_of_each_bin_on_both_layouts():
    # agent 0 sees 1 and 2 in the sector along +x (at 0.3 and 0.9) and 3 in the inner bin;
    # 4 is out of sight
    positions = torch.tensor([[[0.0, 0.0], [0.3, 0.0], [0.9, 0.01], [0.05, 0.05], [3.0, 0.0]]])
    envs = {layout: RendezvousEnv(num_agents=5, batch_size=[1], seed=0, neighbours=layout, observe=["agent_ranges"])
            for layout in ("dense", "sparse")}
    blocks = {}
    for layout, env in envs.items():
        td = env.reset()
        td.set(keys.POSITIONS, positions)
        td = env.reset(td, set_state=True)
        graph = td.get(keys.NEIGHBOURS if layout == "sparse" else keys.ADJACENCY)
        blocks[layout] = agent_ranges(positions, graph, td.get(keys.NEIGHBOUR_BINS), d_lim=1.0, num_bins=9)
        assert torch.equal(td.get(keys.OBSERVATION)[..., 9:], blocks[layout])
    assert torch.equal(blocks["dense"], blocks["sparse"])
    row = blocks["dense"][0, 0]
    assert row[1] == 15 and row[0] == 2 and row.sum() == 17  # ceil(16 * 0.90006) and ceil(16 * 0.0707)
    assert blocks["dense"][0, 4].sum() == 0  # nobody in sight


def test_ranges_of_measured_offsets_equal_the_ranges_of_positions_when_exact():
    from swarm_rl.core.geometry import relative_positions, visible_bins

    positions = torch.rand(3, 12, 2, generator=torch.Generator().manual_seed(4)) * 2.0
    view = visible_bins(positions, d_lim=1.0, r_in=0.2, num_sectors=8)
    exact = agent_ranges(positions, view.visible, view.bins, d_lim=1.0, num_bins=9)
    measured = agent_ranges_of_offsets(relative_positions(positions), view.visible, view.bins, d_lim=1.0, num_bins=9)
    assert torch.equal(measured, exact) and exact.any()


def test_a_noisy_view_rebuilds_every_block_of_the_observation():
    from torchrl.envs import TransformedEnv

    from swarm_rl.transforms import Faults

    env = make_env("rendezvous", num_agents=6, batch_size=[2], seed=1, observe=["agent_ranges", "previous_action"])
    noisy = Faults(observation_noise=0.05).apply(env)
    assert isinstance(noisy, TransformedEnv)
    td = noisy.rollout(4, lambda td: td.set(keys.ACTION, torch.full((2, 6), 3)), break_when_any_done=False)
    obs = td.get(keys.OBSERVATION)
    assert obs.shape[-1] == env.observation_dim == 27
    assert torch.equal(obs[:, 1:, :, 18:], torch.nn.functional.one_hot(torch.tensor(3), 9).float().expand(2, 3, 6, 9))
    assert (obs[..., 9:18] <= RANGE_STEPS).all() and obs[..., 9:18].any()


def test_previous_action_is_the_last_action_taken_and_hold_after_a_reset():
    env = make_env("rendezvous", num_agents=6, batch_size=[2], seed=1, observe=["previous_action"], horizon=3)
    td = env.reset()
    assert torch.equal(td.get(keys.OBSERVATION)[..., 9:], previous_action(torch.zeros(2, 6, dtype=torch.long), 9))
    action = torch.randint(9, (2, 6), generator=torch.Generator().manual_seed(0))
    td.set(keys.ACTION, action)
    out = env.step(td)["next"]
    assert torch.equal(out.get(keys.OBSERVATION)[..., 9:], previous_action(action, 9))
    assert env.observation_dim == 18 and env.observation_scales == (None, 1.0)


def test_unknown_or_repeated_blocks_are_refused_by_name():
    with pytest.raises(ValueError, match="observe must list distinct blocks among agent_ranges, previous_action"):
        RendezvousEnv(num_agents=4, observe=["ranges"])
    with pytest.raises(ValueError, match="observe"):
        RendezvousEnv(num_agents=4, observe=["agent_ranges", "agent_ranges"])
    assert RendezvousEnv(num_agents=4, observe="agent_ranges, previous_action").observe == ("agent_ranges",
                                                                                          "previous_action")
    with pytest.raises(ValueError, match="config field env.observe must list distinct blocks"):
        load_config(["env.observe=[speed]"])
    with pytest.raises(ValueError, match="config field env.params.observe is set by the field env.observe"):
        load_config(["env.params={observe: [agent_ranges]}"])
    # a task's own blocks are known to that task only
    with pytest.raises(ValueError, match="among agent_ranges, previous_action, target_ranges, kept_targets"):
        make_env("particle_assignment", num_agents=4, observe=["ranges"])
    with pytest.raises(ValueError, match="observe must list distinct blocks among agent_ranges, previous_action, got"):
        RendezvousEnv(num_agents=4, observe=["target_ranges"])
    assert list(load_config(["task=particle_assignment", "env.observe=[kept_targets]"]).env.observe) == ["kept_targets"]
    with pytest.raises(ValueError, match="config field env.observe must list distinct blocks among agent_ranges, "
                                         "previous_action, target_ranges, kept_targets"):
        load_config(["task=particle_assignment", "env.observe=[speed]"])


@pytest.mark.parametrize("task", ["rendezvous", "particle_assignment", "guided_navigation"])
def test_every_task_takes_the_blocks_after_its_own_and_both_layouts_agree(task):
    out = []
    for layout in ("dense", "sparse"):
        env = make_env(task, num_agents=12, batch_size=[3], seed=0, neighbours=layout,
                       observe=["agent_ranges", "previous_action"])
        td, g, seen = env.reset(), torch.Generator().manual_seed(0), []
        for _ in range(8):
            td.set(keys.ACTION, torch.randint(env.num_bins, (3, 12), generator=g))
            td = step_mdp(env.step(td), keep_other=True)
            seen.append(td.get(keys.OBSERVATION))
        out.append(torch.stack(seen))
        assert env.observation_spec[keys.OBSERVATION].is_in(td.get(keys.OBSERVATION))
    assert torch.equal(out[0], out[1])
    plain = make_env(task, num_agents=12, batch_size=[3], seed=0)
    assert out[0].shape[-1] == plain.observation_dim + 2 * plain.num_bins


def _assignment_blocks(positions, targets, **env_options):
    """Both particle-assignment blocks of one hand-set state (batch of 1), from the env."""
    from swarm_rl.tasks.particle_assignment.env import ParticleAssignmentEnv

    k = positions.shape[-2]
    env = ParticleAssignmentEnv(num_agents=k, batch_size=[1], seed=0, observe=["target_ranges", "kept_targets"],
                                expert_labels=False, **env_options)
    state = env.reset()["state"].clone()
    state["positions"], state["targets"] = positions.unsqueeze(0), targets.unsqueeze(0)
    made = env._task_blocks(state, ("target_ranges", "kept_targets"))
    return made["target_ranges"][0], made["kept_targets"][0]


def test_assignment_blocks_show_the_nearest_uncovered_target_and_the_targets_an_agent_keeps():
    # target 0 at (0.1, 0) is covered by agents 0 (0.1 away) and 1 (0.2 away): agent 0 keeps it;
    # target 1 at (0.39, 0.6) is uncovered; target 2 at (2, 0) too but out of agent 0's sight
    positions = torch.tensor([[0.0, 0.0], [0.3, 0.0], [5.0, 5.0]])
    targets = torch.tensor([[0.1, 0.0], [0.39, 0.6], [2.0, 0.0]])
    ranges, kept = _assignment_blocks(positions, targets)
    assert kept[0].tolist() == [1, 0, 0, 0, 0, 0, 0, 0, 0]  # the inner bin: 0.1 < r_in
    assert kept[1].sum() == 0 and kept[2].sum() == 0  # agent 1 is farther; agent 2 covers nothing
    sector = 2  # (0.39, 0.6) lies at 57 degrees: sector 1 (centred on 45), bin 2
    steps = math.ceil(math.hypot(0.39, 0.6) * RANGE_STEPS)
    assert ranges[0].tolist() == [steps if b == sector else 0 for b in range(9)]
    gap = math.hypot(0.09, 0.6)  # from agent 1: (0.09, 0.6), 81.5 degrees: sector 2, bin 3
    assert ranges[1].tolist() == [math.ceil(gap * RANGE_STEPS) if b == 3 else 0 for b in range(9)]
    assert ranges[2].sum() == 0


def test_assignment_blocks_equal_a_brute_force_count_on_random_states():
    from swarm_rl.core.geometry import radial_bins

    gen = torch.Generator().manual_seed(0)
    for k in (3, 12, 40):
        positions = torch.rand(k, 2, generator=gen) * 2
        targets = torch.rand(k, 2, generator=gen) * 2
        ranges, kept = _assignment_blocks(positions, targets)
        gap = targets.unsqueeze(0) - positions.unsqueeze(1)  # [K, M, 2]
        d, bins = gap.norm(dim=-1), radial_bins(gap, r_in=0.2, num_sectors=8)
        uncovered = ~(d < 0.35).any(0)
        want_ranges, want_kept = torch.zeros(k, 9), torch.zeros(k, 9)
        for i in range(k):
            for m in range(k):
                if d[i, m] <= 1.0 and uncovered[m]:
                    steps = math.ceil(d[i, m].item() * RANGE_STEPS)
                    b = bins[i, m]
                    want_ranges[i, b] = steps if want_ranges[i, b] == 0 else min(want_ranges[i, b].item(), steps)
                if d[i, m] < 0.35 and d[i, m] <= d[:, m].min():
                    want_kept[i, bins[i, m]] += 1
        assert torch.equal(ranges, want_ranges) and torch.equal(kept, want_kept)
        assert kept.sum() == (~uncovered).sum()  # every covered target has one keeper (no ties here)
