import torch

from swarm_rl import keys
from swarm_rl.tasks import RendezvousEnv
from swarm_rl.core.dynamics import clip_norm, double_integrator, pd_control, repulsion


def test_constant_waypoint_matches_closed_form():
    kp, kd, dt, steps = 4.0, 3.0, 0.1, 12
    offset = torch.tensor([[0.6, 0.0], [0.0, -0.6], [0.0, 0.0]])
    s0 = torch.tensor([[0.0, 0.0], [1.0, 2.0], [-1.0, 0.5]])
    v0 = torch.tensor([[0.0, 0.0], [0.3, 0.1], [-0.2, 0.4]])
    s, v = s0, v0
    for _ in range(steps):
        s, v = double_integrator(s, v, pd_control(offset, v, kp=kp, kd=kd), dt=dt)
    # v_t = v* + (v0 - v*) a^t with a = 1 - dt kd, v* = kp offset / kd; s_t = s0 + dt sum v_tau
    a, v_star = 1 - dt * kd, kp * offset / kd
    v_t = [v_star + (v0 - v_star) * a**t for t in range(1, steps + 1)]
    torch.testing.assert_close(v, v_t[-1])
    torch.testing.assert_close(s, s0 + dt * sum(v_t))


def test_env_step_follows_the_same_closed_form():
    env = RendezvousEnv(num_agents=4, batch_size=[2], u_max=1e6, expert_labels=False, seed=0)
    s0 = torch.tensor([[0.0, 0.0], [0.5, 0.0], [0.0, 0.5], [0.5, 0.5]]).expand(2, 4, 2).clone()
    td = env.reset(env.reset().set(keys.POSITIONS, s0), set_state=True)
    action = torch.tensor([[1, 3, 0, 5], [2, 2, 2, 2]])
    for _ in range(5):
        td = env.step(td.set(keys.ACTION, action))["next"]
    offset = env.action_centres[action]
    a, v_star = 1 - env.dt * env.kd, env.kp * offset / env.kd
    v_t = [v_star * (1 - a**t) for t in range(1, 6)]
    torch.testing.assert_close(td[keys.VELOCITIES], v_t[-1])
    torch.testing.assert_close(td[keys.POSITIONS], s0 + env.dt * sum(v_t))


def test_force_limit_scales_onto_the_limit_and_keeps_direction():
    u = torch.tensor([[3.0, 4.0], [0.3, 0.4], [0.0, 0.0]])
    clipped = clip_norm(u, 1.0)
    torch.testing.assert_close(clipped, torch.tensor([[0.6, 0.8], [0.3, 0.4], [0.0, 0.0]]))


def test_repulsion_is_a_bounded_spring_and_equal_opposite():
    positions = torch.tensor([[[0.0, 0.0], [0.1, 0.0], [5.0, 5.0], [5.0, 5.0]]])
    force = repulsion(positions, safety_radius=0.2, gain=2.0)
    expected = 2.0 * (1 - 0.1 / 0.2)
    torch.testing.assert_close(force[0, 0], torch.tensor([-expected, 0.0]))
    torch.testing.assert_close(force[0, 1], torch.tensor([expected, 0.0]))
    # coincident agents exert nothing (no direction), and nothing is NaN
    torch.testing.assert_close(force[0, 2:], torch.zeros(2, 2))


def test_repulsion_vanishes_beyond_the_safety_radius():
    positions = torch.tensor([[0.0, 0.0], [0.25, 0.0]])
    assert torch.equal(repulsion(positions, safety_radius=0.2, gain=2.0), torch.zeros(2, 2))
