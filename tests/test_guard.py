"""The guard: a policy's action is replaced only where the agent's own view shows it wrong."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import step_mdp

from swarm_rl import keys
from swarm_rl.core.geometry import nearest_action
from swarm_rl.core.neighbours import neighbour_view
from swarm_rl.tasks import ParticleAssignmentEnv, RendezvousEnv
from swarm_rl.evaluation import evaluate
from swarm_rl.evaluation.policies import resolve_policy
from swarm_rl.deploy.guard import Guard, hold_action
from swarm_rl.tasks.particle_assignment import assignment_guard
from swarm_rl.tasks.rendezvous import rendezvous_guard
from swarm_rl.tasks.rendezvous import circumcenter_law
from swarm_rl.deploy.shield import ConnectivityShield
from swarm_rl.modules.channel import MessageChannel
from swarm_rl.tasks import make_env
from examples_loader import load_benchmark  # tests/examples_loader.py

EPS_RV, EPS_PA, D_LIM = 0.7, 0.35, 1.0


def _centres() -> torch.Tensor:
    return RendezvousEnv(num_agents=2, batch_size=[1]).action_centres


def _lists(positions: torch.Tensor, env) -> torch.Tensor:
    return neighbour_view(positions, **env.geometry.as_dict()).neighbours


def _adjacency(positions: torch.Tensor) -> torch.Tensor:
    gap = (positions.unsqueeze(-2) - positions.unsqueeze(-3)).norm(dim=-1)
    return (gap <= D_LIM) & ~torch.eye(positions.shape[-2], dtype=torch.bool)


def _constant(shape, action: int) -> torch.Tensor:
    return torch.full(shape, action, dtype=torch.int64)


def test_rendezvous_guard_moves_exactly_the_holding_agents_that_see_a_neighbour_beyond_eps():
    centres = _centres()
    hold, east = hold_action(centres), int(nearest_action(torch.tensor([0.4, 0.0]), centres))
    positions = torch.tensor([[[0.0, 0.0], [0.4, 0.0], [0.8, 0.0]]])  # diameter 0.8 > eps, all see all
    adjacency = _adjacency(positions)
    out = rendezvous_guard(positions, adjacency, centres, action=_constant((1, 3), hold), eps=EPS_RV)
    law = circumcenter_law(positions, adjacency, centres)
    assert out[0, 0] == law[0, 0] == east  # towards the middle
    assert out[0, 2] == law[0, 2] == nearest_action(torch.tensor([-0.4, 0.0]), centres)
    assert out[0, 1] == hold  # its neighbours are 0.4 away: nothing in its view says otherwise
    moving = _constant((1, 3), east)
    assert torch.equal(rendezvous_guard(positions, adjacency, centres, action=moving, eps=EPS_RV), moving)
    met = positions * 0.5  # diameter 0.4 <= eps: the policy's holds stand
    assert (rendezvous_guard(met, adjacency, centres, action=_constant((1, 3), hold), eps=EPS_RV) == hold).all()


def test_rendezvous_guard_moves_a_stalled_agent_even_where_its_goal_is_within_the_hold_cell():
    centres = _centres()
    hold = hold_action(centres)
    positions = torch.tensor([[[0.0, 0.0], [-0.72, 0.0], [0.75, 0.0]]])  # agent 0's SEC centre: 0.015 east
    adjacency = _adjacency(positions)
    assert circumcenter_law(positions, adjacency, centres)[0, 0] == hold  # the law alone would stay
    out = rendezvous_guard(positions, adjacency, centres, action=_constant((1, 3), hold), eps=EPS_RV)
    assert out[0, 0] == nearest_action(torch.tensor([0.4, 0.0]), centres)


def test_rendezvous_guard_leaves_failed_agents_out():
    centres = _centres()
    hold = hold_action(centres)
    positions = torch.tensor([[[0.0, 0.0], [0.2, 0.0], [0.9, 0.0]]])  # agent 2, 0.9 away, has failed
    failed = torch.tensor([[False, False, True]])
    holding = _constant((1, 3), hold)
    assert (rendezvous_guard(positions, _adjacency(positions), centres, action=holding, eps=EPS_RV) != hold).any()
    out = rendezvous_guard(positions, _adjacency(positions), centres, action=holding, eps=EPS_RV, failed=failed)
    assert (out[0, :2] == hold).all()  # the working pair has met: nothing to do
    alone = torch.tensor([[True, True, False]])  # agent 2 works among failed ones only
    out = rendezvous_guard(positions, _adjacency(positions), centres, action=holding, eps=EPS_RV, failed=alone)
    assert out[0, 2] == hold


def test_rendezvous_guard_reads_either_graph_layout_alike():
    env = RendezvousEnv(num_agents=30, batch_size=[6], seed=2, start="line")
    td = env.reset()
    positions, hold = td.get(keys.POSITIONS), hold_action(env.action_centres)
    action = _constant(positions.shape[:-1], hold)
    dense = rendezvous_guard(positions, td.get(keys.ADJACENCY), env.action_centres, action=action, eps=EPS_RV)
    sparse = rendezvous_guard(positions, _lists(positions, env), env.action_centres, action=action, eps=EPS_RV)
    assert torch.equal(dense, sparse)
    assert (dense != hold).any() and (dense == hold).any()


def _assign(agents, targets, graph, action, **relay):
    return assignment_guard(agents, targets, graph, _centres(), action=action, eps=EPS_PA, d_lim=D_LIM, **relay)


def test_assignment_guard_sends_the_nearest_holding_agent_to_an_uncovered_target_in_sight():
    centres = _centres()
    hold = hold_action(centres)
    holding = _constant((1, 2), hold)
    agents = torch.tensor([[[0.0, 0.0], [0.3, 0.0]]])
    targets = torch.tensor([[[0.0, 0.05], [0.75, 0.0]]])  # target 0 covered by both agents, target 1 by nobody
    both = _adjacency(agents)
    out = _assign(agents, targets, both, holding)
    assert out[0, 1] == nearest_action(torch.tensor([0.45, 0.0]), centres)  # the nearer one goes
    assert out[0, 0] == hold  # it sees agent 1 nearer to the target
    blind = torch.zeros_like(both)  # nobody sees anybody: each thinks it is the nearest
    out = _assign(agents, targets, blind, holding)
    assert out[0, 0] == nearest_action(torch.tensor([0.75, 0.0]), centres) and out[0, 1] != hold
    far = torch.tensor([[[0.0, 0.05], [1.5, 0.0]]])  # the uncovered target is out of everyone's sight
    assert torch.equal(_assign(agents, far, both, holding), holding)
    west = _constant((1, 2), int(nearest_action(torch.tensor([-0.4, 0.0]), centres)))
    assert (west != hold).all()
    assert torch.equal(_assign(agents, targets, both, west), west)  # only holds are sent; target 0 is shared


def test_assignment_guard_sends_a_free_agent_before_a_keeper():
    centres = _centres()
    hold = hold_action(centres)
    agents = torch.tensor([[[0.0, 0.0], [0.9, 0.4]]])  # 0.98 apart: each sees the other
    targets = torch.tensor([[[0.0, 0.05], [0.5, 0.0]]])  # agent 0 keeps target 0; target 1 uncovered
    out = _assign(agents, targets, _adjacency(agents), _constant((1, 2), hold))
    assert out[0, 1] == nearest_action(torch.tensor([-0.4, -0.4]), centres)  # free, though farther: it goes
    assert out[0, 0] == hold  # the keeper sees a free agent that sees the target
    apart = torch.tensor([[[0.0, 0.0], [0.9, 1.4]]])  # the free agent is out of sight of both
    out = _assign(apart, targets, _adjacency(apart), _constant((1, 2), hold))
    assert out[0, 0] == nearest_action(torch.tensor([0.5, 0.0]), centres) and out[0, 1] == hold


def test_assignment_guard_relays_an_uncovered_target_over_the_graph():
    centres = _centres()
    hold, east = hold_action(centres), int(nearest_action(torch.tensor([0.4, 0.0]), centres))
    agents = torch.tensor([[[-0.9, 0.0], [0.0, 0.0], [0.9, 0.0]]])  # a chain: 0 - 1 - 2
    targets = torch.tensor([[[0.9, 0.05], [1.7, 0.0], [5.0, 5.0]]])  # agent 2 keeps 0 and sees 1, uncovered
    adjacency = _adjacency(agents)
    holding = _constant((1, 3), hold)
    one = _assign(agents, targets, adjacency, holding, rounds=1)
    assert one[0, 1] == east  # it hears agent 2, which sees the target
    assert one[0, 0] == hold  # two hops away: not heard in one round
    assert one[0, 2] == nearest_action(torch.tensor([0.8, 0.0]), centres)  # the keeper claims it
    two = _assign(agents, targets, adjacency, holding, rounds=2)
    assert two[0, 0] == two[0, 1] == east
    moving = holding.clone()
    moving[0, 0] = int(nearest_action(torch.tensor([0.0, 0.4]), centres))
    assert _assign(agents, targets, adjacency, moving, rounds=2)[0, 0] == moving[0, 0]  # only holds relay
    lists = _lists(agents, ParticleAssignmentEnv(num_agents=3, batch_size=[1]))
    assert torch.equal(_assign(agents, targets, lists, holding, rounds=2), two)
    for bad in (0, 1.5, True):
        with pytest.raises(ValueError, match="relay rounds"):
            _assign(agents, targets, adjacency, holding, rounds=bad)


def test_the_assignment_guards_relay_hears_only_what_the_channel_delivers():
    centres = _centres()
    hold, east = hold_action(centres), int(nearest_action(torch.tensor([0.4, 0.0]), centres))
    agents = torch.tensor([[[-0.9, 0.0], [0.0, 0.0], [0.9, 0.0]]])  # a chain: 0 - 1 - 2
    targets = torch.tensor([[[0.9, 0.05], [1.7, 0.0], [5.0, 5.0]]])
    adjacency = _adjacency(agents)
    lists = _lists(agents, ParticleAssignmentEnv(num_agents=3, batch_size=[1]))
    holding = _constant((1, 3), hold)
    perfect = _assign(agents, targets, adjacency, holding, rounds=2)
    assert perfect[0, 0] == perfect[0, 1] == east  # relayed over two hops
    for graph in (adjacency, lists):
        assert torch.equal(_assign(agents, targets, graph, holding, rounds=2, channel=MessageChannel()), perfect)
        lost = _assign(agents, targets, graph, holding, rounds=2, channel=MessageChannel(dropout=1.0))
        assert lost[0, 0] == lost[0, 1] == hold  # every relay message lost: nobody hears of the target
        assert lost[0, 2] == perfect[0, 2]  # the keeper sees the target itself
    # agent 0 hears of two targets, the one west (via agent 1) nearer than the one east (via 2)
    agents = torch.tensor([[[0.0, 0.0], [-0.9, 0.0], [0.9, 0.0]]])
    targets = torch.tensor([[[-1.5, 0.0], [1.8, 0.0], [9.0, 9.0]]])
    west = int(nearest_action(torch.tensor([-0.4, 0.0]), centres))
    for graph in (_adjacency(agents), _lists(agents, ParticleAssignmentEnv(num_agents=3, batch_size=[1]))):
        assert _assign(agents, targets, graph, holding, rounds=1)[0, 0] == west
        heading = {int(_assign(agents, targets, graph, holding, rounds=1,
                               channel=MessageChannel(noise=10.0, seed=seed))[0, 0]) for seed in range(12)}
        assert heading == {west, east}  # the noise on the distances heard sends it either way


def test_a_guarded_policy_relays_through_the_policys_channel_and_rendezvous_sends_nothing():
    channel = MessageChannel(dropout=0.5, seed=1)
    guarded = resolve_policy("guard:centralized", ParticleAssignmentEnv(num_agents=4, batch_size=[1]), channel=channel)
    assert guarded.law.keywords["channel"] is channel
    assert "channel" not in resolve_policy("guard:centralized", RendezvousEnv(num_agents=4, batch_size=[1]),
                                           channel=channel).law.keywords  # its law passes no messages


def test_assignment_guard_sends_only_the_nearer_of_two_keepers():
    centres = _centres()
    hold = hold_action(centres)
    agents = torch.tensor([[[0.0, 0.0], [0.8, 0.0]]])
    targets = torch.tensor([[[0.0, 0.05], [0.8, 0.05], [0.45, 0.45]]])  # each keeps one; target 2 uncovered
    out = _assign(agents, targets, _adjacency(agents), _constant((1, 2), hold))
    assert out[0, 1] == nearest_action(torch.tensor([-0.35, 0.45]), centres) and out[0, 0] == hold


def test_assignment_guard_relays_along_the_shortest_path_and_never_away_from_a_target_in_sight():
    centres = _centres()
    hold = hold_action(centres)
    east, north = (int(nearest_action(torch.tensor(offset), centres)) for offset in ([0.4, 0.0], [0.0, 0.4]))
    agents = torch.tensor([[[0.0, 0.0], [0.0, 0.95], [0.5, 0.0]]])  # agent 0 sees both keepers, they not each other
    targets = torch.tensor([[[0.0, 1.0], [0.55, 0.0], [0.0, 1.75], [1.4, 0.0]]])
    # keeper 1 is 0.8 from uncovered target 2 but 0.95 away; keeper 2 is 0.9 from target 3 but 0.5 away
    out = _assign(agents, targets, _adjacency(agents), _constant((1, 3), hold))
    assert out[0, 0] == east != north  # 0.5 + 0.9 < 0.95 + 0.8
    agents = torch.tensor([[[0.0, 0.0], [0.6, 0.75], [-0.2, 0.0]]])
    targets = torch.tensor([[[0.9, 0.0]]])  # agent 0 sees it, agent 1 (free, nearer) claims it, agent 2 is blind
    out = _assign(agents, targets, _adjacency(agents), _constant((1, 3), hold))
    assert out[0, 1] == nearest_action(torch.tensor([0.3, -0.75]), centres)
    assert out[0, 0] == hold  # it defers; the relay must not lead it round through agent 2, away from the target
    assert out[0, 2] == east  # agent 2 hears of the target from agent 0


def test_assignment_guard_keeps_the_nearest_agent_on_each_covered_target():
    centres = _centres()
    hold = hold_action(centres)
    agents = torch.tensor([[[0.0, 0.0], [2.0, 0.0]]])
    targets = torch.tensor([[[0.2, 0.1], [2.0, 0.1]]])  # each agent alone covers one, no target uncovered
    away = _constant((1, 2), int(nearest_action(torch.tensor([-0.4, 0.0]), centres)))
    assert (away != hold).all()
    out = _assign(agents, targets, _adjacency(agents), away)
    assert out[0, 0] == nearest_action(torch.tensor([0.2, 0.1]), centres)  # back onto its target
    assert out[0, 1] == nearest_action(torch.tensor([0.0, 0.1]), centres)
    in_sight = torch.tensor([[[0.2, 0.1], [0.8, 0.0]]])  # agent 0 sees an uncovered target: it may leave
    out = _assign(agents, in_sight, _adjacency(agents), away)
    assert out[0, 0] == away[0, 0]
    assert out[0, 1] == away[0, 1]  # agent 1 covers nothing: not kept
    three = torch.cat([agents, torch.tensor([[[0.1, 0.1]]])], dim=1)  # a third agent shares agent 0's target
    goals = torch.tensor([[[0.2, 0.1], [2.32, 0.0], [2.0, 0.33]]])  # agent 1 alone covers two, 0.32 and 0.33 away
    east, north = (int(nearest_action(torch.tensor(offset), centres)) for offset in ([0.32, 0.0], [0.0, 0.33]))
    assert len({east, north, hold}) == 3
    out = _assign(three, goals, _adjacency(three), _constant((1, 3), int(away[0, 0])))
    assert out[0, 0] == away[0, 0]  # target 0 is covered twice: the farther of its coverers is free to go
    assert out[0, 2] == nearest_action(torch.tensor([0.1, 0.0]), centres)  # the nearer one keeps it
    assert out[0, 1] == east  # the nearer of its two


def test_assignment_guard_heads_for_the_nearest_of_its_targets_and_reads_either_layout():
    centres = _centres()
    hold = hold_action(centres)
    agents = torch.tensor([[[0.0, 0.0]]])
    targets = torch.tensor([[[0.0, 0.9], [-0.5, 0.0]]])  # two uncovered targets in sight
    out = _assign(agents, targets, torch.zeros(1, 1, 1, dtype=torch.bool), _constant((1, 1), hold))
    assert out[0, 0] == nearest_action(torch.tensor([-0.5, 0.0]), centres)
    env = ParticleAssignmentEnv(num_agents=40, batch_size=[5], seed=1)
    td = env.reset()
    positions, goals = td.get(keys.POSITIONS), td.get(keys.TARGETS)
    action = torch.randint(len(centres), positions.shape[:-1], generator=torch.Generator().manual_seed(0))
    action[:, ::2] = hold
    dense = _assign(positions, goals, td.get(keys.ADJACENCY), action)
    sparse = _assign(positions, goals, _lists(positions, env), action)
    assert torch.equal(dense, sparse)
    assert (dense != action).any() and (dense == action).any()


def test_both_guards_pass_an_empty_swarm_through():
    centres = _centres()
    none, action = torch.zeros(2, 0, 2), torch.zeros(2, 0, dtype=torch.int64)
    graph = torch.zeros(2, 0, 0, dtype=torch.bool)
    assert rendezvous_guard(none, graph, centres, action=action, eps=EPS_RV).shape == (2, 0)
    assert assignment_guard(none, none, graph, centres, action=action, eps=EPS_PA, d_lim=D_LIM).shape == (2, 0)


class Constant(TensorDictModuleBase):
    """Every agent takes one action."""

    def __init__(self, action: int):
        super().__init__()
        self.action = action
        self.in_keys, self.out_keys = [keys.POSITIONS], [keys.ACTION]

    def forward(self, td):
        td.set(keys.ACTION, _constant(td.get(keys.POSITIONS).shape[:-1], self.action))
        return td


def _guarded(policy, env) -> Guard:
    law = resolve_policy("guard:centralized", env)  # the task's law, bound for env
    return Guard(policy, law.law, law.law_keys, centres=env.action_centres, optional_keys=law.optional_keys)


def test_the_guard_module_passes_the_policy_action_through_its_law():
    env = RendezvousEnv(num_agents=3, batch_size=[1])
    hold = hold_action(env.action_centres)
    td = TensorDict({keys.POSITIONS: torch.tensor([[[0.0, 0.0], [0.4, 0.0], [0.8, 0.0]]]),
                     keys.ADJACENCY: _adjacency(torch.tensor([[[0.0, 0.0], [0.4, 0.0], [0.8, 0.0]]]))},
                    batch_size=[1])
    expected = rendezvous_guard(td.get(keys.POSITIONS), td.get(keys.ADJACENCY), env.action_centres,
                                action=_constant((1, 3), hold), eps=env.eps)
    assert torch.equal(_guarded(Constant(hold), env)(td.clone()).get(keys.ACTION), expected)
    moving = next(a for a in range(len(env.action_centres)) if a != hold)
    assert (_guarded(Constant(moving), env)(td.clone()).get(keys.ACTION) == moving).all()


def test_a_holding_policy_behind_the_guard_covers_a_target_in_sight_and_stays():
    env = ParticleAssignmentEnv(num_agents=1, batch_size=[1], seed=0)
    policy = _guarded(Constant(hold_action(env.action_centres)), env)
    td = env.reset()
    td.set(keys.POSITIONS, td.get(keys.TARGETS) + torch.tensor([0.7, 0.0]))  # sees its target, does not cover it
    for step in range(60):
        td = step_mdp(env.step(policy(td)), keep_other=True)
        if step >= 40:
            assert (td.get(keys.POSITIONS) - td.get(keys.TARGETS)).norm(dim=-1).max() < env.eps


def test_guarded_names_resolve_and_bad_ones_are_refused():
    env = RendezvousEnv(num_agents=5, batch_size=[2])
    assert isinstance(resolve_policy("guard:centralized", env), Guard)
    both = resolve_policy("shield:guard:centralized", env)
    assert isinstance(both, ConnectivityShield) and isinstance(both.policy, Guard)
    for bad in ("guard:", "shield:guard:", "guard:guard:centralized", "guard:shield:centralized",
                "shield:shield:centralized", "shield:guard:guard:centralized"):
        with pytest.raises(ValueError, match=f"policy '{bad}': write \\[shield:\\]\\[guard:\\]NAME"):
            resolve_policy(bad, env)
    with pytest.raises(ValueError, match="unknown policy"):
        resolve_policy("guard:nope", env)
    navigation = make_env("guided_navigation", num_agents=3, batch_size=[1])
    with pytest.raises(ValueError, match="policy 'shield:guard:x.pt': the guided_navigation task has no guard "
                                         "law .*tasks with one: rendezvous, particle_assignment"):
        resolve_policy("shield:guard:x.pt", navigation)  # refused before the file is looked for


def test_every_task_has_the_hold_policy_and_it_holds_everywhere():
    from swarm_rl.tasks import task_names

    for task in task_names():
        env = make_env(task, num_agents=4, batch_size=[2], seed=1)
        td = resolve_policy("hold", env)(env.reset())
        assert torch.equal(td.get(keys.ACTION), torch.full((2, 4), hold_action(env.action_centres)))


def test_the_guard_through_evaluate_unsticks_the_hold_policy():
    rows = evaluate(task="rendezvous", policies=["hold", "guard:hold"], agents=[12], trials=6, seed=5, progress=False)
    plain, guarded = rows
    assert [plain["policy"], guarded["policy"]] == ["hold", "guard:hold"]
    assert plain["convergence_rate"] == 0.0 and guarded["convergence_rate"] == 100.0
    assert guarded["guard_pct"] > 0 and math.isnan(plain["guard_pct"])


@pytest.mark.slow
def test_the_training_final_table_runs_the_guarded_policy(tmp_path, tiny_run):
    from swarm_rl.trainers.config import load_config
    from swarm_rl.trainers.dagger import train

    assert load_config(["task=particle_assignment"]).eval.guard  # the particle-assignment default
    assignment = ["task=particle_assignment", *tiny_run, "buffer.capacity=0", f"logger.out_dir={tmp_path / 'pa'}"]
    rows = train(load_config(assignment), progress=False)["rows"]
    assert [r["policy"] for r in rows] == ["centralized", "learned", "guard:learned"]
    assert load_config([]).eval.guard and load_config([]).eval.shield  # the rendezvous default
    rows = train(load_config([*tiny_run, f"logger.out_dir={tmp_path / 'rv'}"]), progress=False)["rows"]
    assert [r["policy"] for r in rows] == ["centralized", "learned", "shield:guard:learned"]
    with pytest.raises(ValueError, match="eval.guard.*guided_navigation"):
        load_config(["task=guided_navigation", "eval.guard=true"])


def test_the_deadlock_census_finds_each_uncovered_target_and_who_is_next_to_it():
    census = load_benchmark("assignment_deadlocks")
    # agent 0 keeps target 0 and is 0.4 from the uncovered target 1; agent 1 covers target 0
    # too but farther, so it is free; agent 2 keeps target 2, far away
    positions = torch.tensor([[0.0, 0.0], [0.25, -0.1], [3.0, 0.0]])
    targets = torch.tensor([[0.1, 0.0], [0.0, 0.4], [3.0, 0.1]])
    (target,) = census.uncovered_targets(positions, targets, eps=0.35)
    assert target["nearest"] == pytest.approx(0.4) and target["nearest_keeps"]
    assert target["nearest_free"] == pytest.approx(math.hypot(0.25, 0.5))
    assert census.uncovered_targets(positions, targets[[0, 2]], eps=0.35) == []
