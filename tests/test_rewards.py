import pytest
import torch

from swarm_rl import keys
from swarm_rl.tasks import ParticleAssignmentEnv, RendezvousEnv
from swarm_rl.envs.rewards import (
    assignment_reward, collision_pairs, newly_covered, rendezvous_reward, step_penalty,
)

B, K = 3, 5


def _line(spacing: float) -> torch.Tensor:
    """[K, 2] agents on the x axis, ``spacing`` apart."""
    return torch.stack([spacing * torch.arange(K, dtype=torch.float32), torch.zeros(K)], dim=-1)


def _step(env, positions, action, targets=None):
    td = env.reset()
    td.set(keys.POSITIONS, positions)
    if targets is not None:
        td.set(keys.TARGETS, targets)
    before = env.reset(td, set_state=True)
    return before, env.step(before.clone().set(keys.ACTION, action))["next"]


def test_step_penalty_is_minus_the_weight_until_the_goal():
    terminated = torch.tensor([[False], [True], [False]])
    assert step_penalty(terminated, 0.5).tolist() == [[-0.5], [0.0], [-0.5]]


def test_rendezvous_reward_adds_the_weighted_diameter_decrease():
    reward = rendezvous_reward(
        terminated=torch.tensor([[False], [True], [False]]), previous_diameter=torch.tensor([[2.0], [1.0], [1.0]]),
        diameter=torch.tensor([[1.5], [0.6], [1.25]]), step_weight=1.0, shaping_weight=2.0,
    )
    torch.testing.assert_close(reward, torch.tensor([[0.0], [0.8], [-1.5]]))


def test_collision_pairs_counts_unordered_pairs_closer_than_the_radius():
    positions = torch.zeros(2, 4, 2)
    positions[0, :, 0] = torch.tensor([0.0, 0.05, 0.09, 1.0])  # pairs (0,1), (0,2), (1,2)
    positions[1, :, 0] = torch.tensor([0.0, 0.2, 0.4, 0.6])
    assert collision_pairs(positions, 0.1).tolist() == [[3], [0]]


def test_assignment_reward_counts_new_covers_collisions_and_steps():
    positions = torch.zeros(2, 3, 2)
    positions[0, :, 0] = torch.tensor([0.0, 0.05, 1.0])  # one colliding pair
    positions[1, :, 0] = torch.tensor([0.0, 1.0, 2.0])
    reward = assignment_reward(
        terminated=torch.tensor([[False], [True]]), previous_covered=torch.tensor([[1], [1]]),
        covered=torch.tensor([[2], [3]]), positions=positions, step_weight=1.0, cover_weight=0.5,
        collision_weight=0.25, collision_radius=0.1,
    )
    torch.testing.assert_close(reward, torch.tensor([[-1.0 + 0.5 - 0.25], [1.0]]))
    assert newly_covered(torch.tensor([[3]]), torch.tensor([[2]]), 2.0).tolist() == [[-2.0]]


def test_default_reward_is_minus_one_per_step_until_rendezvous():
    env = RendezvousEnv(num_agents=K, batch_size=[B], seed=0)
    positions = torch.stack([_line(0.1), _line(0.3), _line(0.2)])  # diameters 0.4, 1.2, 0.8
    _, after = _step(env, positions, torch.zeros(B, K, dtype=torch.long))  # hold: nobody moves
    reward = after[keys.REWARD]
    assert reward.shape == (B, K, 1)
    assert reward[..., 0].tolist() == [[0.0] * K, [-1.0] * K, [-1.0] * K]


def test_rendezvous_env_reward_is_the_penalty_plus_the_shaped_diameter_decrease():
    env = RendezvousEnv(num_agents=K, batch_size=[B], seed=0, step_penalty=0.5, diameter_shaping=2.0)
    positions = torch.stack([_line(0.3), _line(0.25), _line(0.2)])
    towards_middle = torch.tensor([1, 1, 0, 5, 5]).expand(B, K)  # sector 1 points to +x, 5 to -x
    before, after = _step(env, positions, towards_middle)
    decrease = before[keys.DIAMETER] - after[keys.DIAMETER]
    assert (decrease > 0).all()
    expected = torch.where(after[keys.TERMINATED], 0.0, -0.5) + 2.0 * decrease  # [B, 1]
    torch.testing.assert_close(after[keys.REWARD], expected.unsqueeze(-1).expand(B, K, 1))


def test_assignment_env_reward_counts_covers_and_collisions_of_a_hand_built_state():
    env = ParticleAssignmentEnv(num_agents=K, batch_size=[B], seed=0, cover_reward=1.0,
                                collision_penalty=0.5, collision_radius=0.1)
    positions = _line(0.5).expand(B, K, 2).clone()
    positions[0, 1] = positions[0, 0] + torch.tensor([0.02, 0.0])  # a colliding pair in swarm 0
    targets = positions + torch.tensor([0.0, 0.6])  # every target 0.6 above its agent: uncovered
    targets[1, :2] = positions[1, :2]  # swarm 1: two targets already covered
    up = torch.full((B, K), 3)  # sector 3 points to +y: towards the targets
    before, after = _step(env, positions, up, targets)
    covered_change = (after[keys.NUM_COVERED] - before[keys.NUM_COVERED]).float()
    pairs = collision_pairs(after[keys.POSITIONS], 0.1).float()
    expected = torch.where(after[keys.TERMINATED], 0.0, -1.0) + covered_change - 0.5 * pairs
    torch.testing.assert_close(after[keys.REWARD][:, 0], expected)
    assert pairs[0].item() == 1 and pairs[1:].sum().item() == 0
    assert before[keys.NUM_COVERED].squeeze(-1).tolist() == [0, 2, 0]


@pytest.mark.parametrize(("cls", "weights"), [
    (RendezvousEnv, {"diameter_shaping": 3.0}),
    (ParticleAssignmentEnv, {"cover_reward": 2.0, "collision_penalty": 1.0}),
])
def test_reward_weights_leave_physics_and_observations_bit_identical(cls, weights):
    plain, weighted = cls(num_agents=K, batch_size=[B], seed=4), cls(num_agents=K, batch_size=[B], seed=4, **weights)
    gen = torch.Generator().manual_seed(1)
    td_a, td_b = plain.reset(), weighted.reset()
    for _ in range(6):
        action = torch.randint(plain.num_bins, (B, K), generator=gen)
        td_a = plain.step(td_a.set(keys.ACTION, action))["next"]
        td_b = weighted.step(td_b.set(keys.ACTION, action))["next"]
        assert (td_a.exclude(keys.REWARD) == td_b.exclude(keys.REWARD)).all()


@pytest.mark.parametrize(("cls", "name"), [
    (RendezvousEnv, "step_penalty"), (RendezvousEnv, "diameter_shaping"),
    (ParticleAssignmentEnv, "cover_reward"), (ParticleAssignmentEnv, "collision_penalty"),
    (ParticleAssignmentEnv, "collision_radius"),
])
def test_negative_reward_weights_are_rejected_by_name(cls, name):
    with pytest.raises(ValueError, match=name):
        cls(num_agents=K, **{name: -1.0})
