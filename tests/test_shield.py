"""The connectivity shield: no visibility link of a start from rest ever breaks."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

from swarm_rl import keys
from swarm_rl.tasks import RendezvousEnv
from swarm_rl.evaluation import evaluate
from swarm_rl.evaluation.policies import resolve_policy
from swarm_rl.deploy import ConnectivityShield
from swarm_rl.core.links import agent_link_keeping_actions, braking_points, link_keeping_actions, nearest_allowed
from swarm_rl.core.neighbours import neighbour_view

PARAMS = {"d_lim": 1.0, "dt": 0.1, "kp": 4.0, "kd": 3.0, "u_max": 3.0}


class RandomPolicy(TensorDictModuleBase):
    """Uniform random actions, with logits (all equal but one favourite per agent)."""

    def __init__(self, num_bins: int, seed: int):
        super().__init__()
        self.num_bins = num_bins
        self.generator = torch.Generator().manual_seed(seed)
        self.in_keys, self.out_keys = [keys.POSITIONS], [keys.ACTION, keys.LOGITS]

    def forward(self, td):
        shape = td.get(keys.POSITIONS).shape[:-1]
        action = torch.randint(self.num_bins, shape, generator=self.generator)
        td.set(keys.ACTION, action)
        td.set(keys.LOGITS, torch.nn.functional.one_hot(action, self.num_bins).float() * 3.0)
        return td


def _links(td) -> torch.Tensor:
    return td.get(keys.ADJACENCY).clone()


def _broken_start_links(env, policy, steps: int = 80) -> bool:
    """Does any link of the start (from rest) break within ``steps`` steps of ``policy``?"""
    td = env.reset()
    assert td.get(keys.VELOCITIES).abs().max() == 0  # at rest: every link is protected
    start_links = _links(td)
    for _ in range(steps):
        td = step_mdp(env.step(policy(td)), keep_other=True)
        if (start_links & ~_links(td)).any():
            return True
    return False


@pytest.mark.parametrize("start", ["disc", "line", "ring"])
def test_no_link_of_the_start_ever_breaks_under_random_actions(start):
    def env():
        return RendezvousEnv(num_agents=12, batch_size=[16], seed=3, start=start)

    assert _broken_start_links(env(), RandomPolicy(9, seed=4))  # the random walk alone splits them
    assert not _broken_start_links(env(), ConnectivityShield(RandomPolicy(9, seed=4), env()))


def test_two_agents_at_the_edge_may_close_in_but_not_part():
    positions = torch.tensor([[[0.0, 0.0], [0.99, 0.0]]])
    velocities = torch.zeros(1, 2, 2)
    adjacency = torch.tensor([[[False, True], [True, False]]])
    env = RendezvousEnv(num_agents=2, batch_size=[1])
    allowed = link_keeping_actions(positions, velocities, adjacency, env.action_centres, **PARAMS)
    centres = env.action_centres
    away = int(torch.argmin(centres[:, 0]))  # agent 0 moving to -x
    towards = int(torch.argmax(centres[:, 0]))
    assert allowed[0, 0, 0] and allowed[0, 1, 0]  # hold
    assert not allowed[0, 0, away] and allowed[0, 0, towards]
    assert not allowed[0, 1, towards] and allowed[0, 1, away]  # mirrored for agent 1
    # unlinked agents are free
    free = link_keeping_actions(positions, velocities, torch.zeros_like(adjacency), centres, **PARAMS)
    assert free.all()


def test_a_moving_agent_must_brake_in_time():
    """Far apart and moving apart fast: even "keep going" along the link is refused once the
    braking points would part; hold stays allowed while the braking points are within d."""
    positions = torch.tensor([[[0.0, 0.0], [0.5, 0.0]]])
    speed = 0.8
    velocities = torch.tensor([[[-speed, 0.0], [speed, 0.0]]])
    b = braking_points(positions, velocities, dt=0.1, kd=3.0)
    assert torch.allclose(b[0, 1, 0] - b[0, 0, 0], torch.tensor(0.5 + 2 * speed * 0.7 / 3.0))
    env = RendezvousEnv(num_agents=2, batch_size=[1])
    centres = env.action_centres
    adjacency = torch.tensor([[[False, True], [True, False]]])
    allowed = link_keeping_actions(positions, velocities, adjacency, centres, **PARAMS)
    away = int(torch.argmin(centres[:, 0]))
    assert not allowed[0, 0, away]
    assert allowed[0, :, 0].all()


def test_replacement_follows_the_logits_and_exploration():
    env = RendezvousEnv(num_agents=2, batch_size=[1])
    centres = env.action_centres
    away = int(torch.argmin(centres[:, 0]))
    second = int(torch.argmax(centres[:, 0]))

    class Fixed(TensorDictModuleBase):
        in_keys, out_keys = [keys.POSITIONS], [keys.ACTION, keys.LOGITS]

        def forward(self, td):
            logits = torch.zeros(1, 2, env.num_bins)
            logits[..., away] = 5.0
            logits[..., second] = 4.0
            td.set(keys.LOGITS, logits)
            td.set(keys.ACTION, torch.full((1, 2), away))
            return td

    td = TensorDict(
        {keys.POSITIONS: torch.tensor([[[0.0, 0.0], [0.99, 0.0]]]), keys.VELOCITIES: torch.zeros(1, 2, 2),
         keys.ADJACENCY: torch.tensor([[[False, True], [True, False]]])},
        batch_size=[1],
    )
    shield = ConnectivityShield(Fixed(), env)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        action = shield(td.clone()).get(keys.ACTION)
    assert action[0, 0] == second  # agent 0 may not move away: its next favourite
    assert action[0, 1] == away  # agent 1 moving to -x closes in: kept
    allowed = link_keeping_actions(td.get(keys.POSITIONS), td.get(keys.VELOCITIES), td.get(keys.ADJACENCY),
                                   centres, **PARAMS)
    torch.manual_seed(0)
    with set_exploration_type(ExplorationType.RANDOM):
        for _ in range(20):
            action = shield(td.clone()).get(keys.ACTION)
            assert allowed.gather(-1, action.unsqueeze(-1)).all()


def test_shielded_names_resolve_and_bad_ones_are_refused():
    env = RendezvousEnv(num_agents=5, batch_size=[2])
    assert isinstance(resolve_policy("shield:centralized", env), ConnectivityShield)
    for bad in ("shield:", "shield:shield:centralized"):
        with pytest.raises(ValueError, match="shield:"):
            resolve_policy(bad, env)
    with pytest.raises(ValueError, match="unknown policy"):
        resolve_policy("shield:nope", env)


def test_the_learned_policy_behind_the_shield_through_evaluate():
    """An elongated start that splits the swarms of a policy trained on discs alone; behind
    the shield fewer split (a higher CR), and the rows carry the shielded name."""
    learned = "checkpoints/rendezvous_n25_disc.pt"
    rows = evaluate(task="rendezvous", policies=[learned, f"shield:{learned}"], agents=[40], trials=6,
                    seed=1000, env_kwargs={"start": "rectangle"}, progress=False)
    by_name = {row["policy"]: row for row in rows}
    assert by_name[learned]["convergence_rate"] < 100
    assert by_name[f"shield:{learned}"]["convergence_rate"] > by_name[learned]["convergence_rate"]


def test_neighbour_lists_give_the_adjacency_answer():
    """The sparse layout (neighbour lists padded with K) allows exactly what the dense
    adjacency allows."""
    gen = torch.Generator().manual_seed(0)
    positions = torch.rand(3, 15, 2, generator=gen) * 3
    velocities = (torch.rand(3, 15, 2, generator=gen) - 0.5) * 1.2
    adjacency = (positions.unsqueeze(-2) - positions.unsqueeze(-3)).square().sum(-1) <= 1.0
    adjacency.diagonal(dim1=-2, dim2=-1).fill_(False)
    width = int(adjacency.sum(-1).max())
    lists = torch.full((3, 15, width), 15)
    for b in range(3):
        for i in range(15):
            seen = adjacency[b, i].nonzero().squeeze(-1)
            lists[b, i, : len(seen)] = seen
    centres = RendezvousEnv(num_agents=2, batch_size=[1]).action_centres
    dense = link_keeping_actions(positions, velocities, adjacency, centres, **PARAMS)
    sparse = link_keeping_actions(positions, velocities, lists, centres, **PARAMS)
    assert torch.equal(dense, sparse)
    assert not dense.all()  # some action is refused somewhere: the comparison means something
    with_self = adjacency | torch.eye(15, dtype=torch.bool)  # an adjacency that marks each agent itself
    assert torch.equal(link_keeping_actions(positions, velocities, with_self, centres, **PARAMS), dense)


@pytest.mark.slow
def test_the_shield_runs_on_the_sparse_layout_as_on_the_dense():
    rows = {
        layout: evaluate(task="rendezvous", policies=["shield:averaging"], agents=[25], trials=3, seed=5,
                         env_kwargs={"start": "rectangle", "neighbours": layout}, hold_steps=5, progress=False)
        for layout in ("dense", "sparse")
    }
    assert rows["dense"] == rows["sparse"]


@pytest.mark.slow
def test_the_training_final_table_runs_the_shielded_policy(tmp_path, tiny_run):
    from swarm_rl.trainers.config import load_config
    from swarm_rl.trainers.dagger import train

    tiny = [*tiny_run, "eval.guard=false"]
    assert load_config([]).eval.shield  # the rendezvous default
    shielded = train(load_config([*tiny, f"logger.out_dir={tmp_path / 'a'}"]), progress=False)["rows"]
    assert [r["policy"] for r in shielded] == ["centralized", "learned", "shield:learned"]
    plain = train(load_config([*tiny, "eval.shield=false", f"logger.out_dir={tmp_path / 'b'}"]), progress=False)["rows"]
    assert [r["policy"] for r in plain] == ["centralized", "learned"]


class _Constant(TensorDictModuleBase):
    """Every swarm takes the same actions, one per agent, at every step."""

    def __init__(self, actions):
        super().__init__()
        self.actions = torch.tensor(actions)
        self.in_keys, self.out_keys = [keys.OBSERVATION], [keys.ACTION]

    def forward(self, td):
        td.set(keys.ACTION, self.actions.expand(*td.batch_size, -1).clone())
        return td


def _pair_env(monkeypatch, sparse=False):
    """Two agents 0.95 apart (d_lim 1, eps 0.7): one visibility link, not yet met."""
    env = RendezvousEnv(num_agents=2, batch_size=[3], seed=0, expert_labels=False, horizon=30,
                        neighbours="sparse" if sparse else "dense")
    start = torch.tensor([[0.0, 0.0], [0.95, 0.0]])

    def sample(n):
        return TensorDict({"positions": start.expand(n, -1, -1).clone(), "velocities": torch.zeros(n, 2, 2)},
                          batch_size=[n])

    monkeypatch.setattr(env, "_sample_states", sample)
    return env


@pytest.mark.parametrize("sparse", [False, True], ids=["dense", "sparse"])
def test_the_wrapper_counters_see_a_shield_that_must_correct_and_one_that_must_not(monkeypatch, sparse):
    from swarm_rl.evaluation import run_episodes
    from swarm_rl.deploy.shield import ConnectivityShield
    from swarm_rl.tasks import make_guard

    env = _pair_env(monkeypatch, sparse)
    apart = _Constant([5, 1])  # agent 0 heads for -x, agent 1 for +x: the link breaks
    alone = run_episodes(env, apart)
    assert alone.changed == {} and alone.lost_links.tolist() == [1, 1, 1]
    shielded = run_episodes(env, ConnectivityShield(apart, env))
    assert shielded.lost_links.tolist() == [0, 0, 0]
    assert (shielded.changed["shield"] > 0).all() and shielded.agent_steps.tolist() == [60, 60, 60]  # never met
    hold = _Constant([0, 0])  # holding breaks nothing: the shield never acts, the guard moves both
    untouched = run_episodes(env, ConnectivityShield(hold, env))
    assert untouched.changed["shield"].tolist() == [0, 0, 0] and untouched.lost_links.tolist() == [0, 0, 0]
    guarded = run_episodes(env, ConnectivityShield(make_guard(hold, env), env))
    assert (guarded.changed["guard"] > 0).all() and not guarded.times.isnan().any()
    assert (guarded.agent_steps == 2 * guarded.times.long()).all()  # counted up to each swarm's goal


def test_evaluate_reports_the_wrapper_shares_and_the_lost_links():
    rows = evaluate(task="rendezvous", policies=["circumcenter", "shield:guard:circumcenter"], agents=[6],
                    trials=3, seed=1000, progress=False)
    plain, wrapped = rows
    assert math.isnan(plain["shield_pct"]) and math.isnan(plain["guard_pct"])
    assert 0 <= wrapped["shield_pct"] <= 100 and 0 <= wrapped["guard_pct"] <= 100
    assert wrapped["lost_start_links"] == 0 and plain["lost_start_links"] >= 0
    from swarm_rl.evaluation import format_table

    table = format_table(rows)
    assert "| shield % | guard % | lost links |" in table and "| - | - |" in table


@pytest.mark.parametrize("sparse", [False, True])
def test_one_agents_filter_equals_the_swarms_exactly(sparse):
    """What one robot computes from its neighbours' offsets and velocities is, agent by
    agent, the batched filter's answer on a moving swarm."""
    env = RendezvousEnv(num_agents=30, batch_size=[4], seed=2, start="line", neighbours="sparse" if sparse else "dense")
    td = env.reset()
    policy = RandomPolicy(env.num_bins, seed=4)
    centres, params = env.action_centres, {"d_lim": env.d_lim, **env.gains.as_dict()}
    for _ in range(12):
        td = step_mdp(env.step(policy(td)), keep_other=True)
    s, v = td.get(keys.POSITIONS), td.get(keys.VELOCITIES)
    graph = td.get(keys.NEIGHBOURS if sparse else keys.ADJACENCY)
    allowed = link_keeping_actions(s, v, graph, centres, **params)
    assert not allowed.all()  # the random swarm has links to keep
    lists = neighbour_view(s, **env.geometry.as_dict()).neighbours  # [B, K, D] padded with K
    seen = lists < env.num_agents
    index = lists.clamp(max=env.num_agents - 1)
    gather = lambda x: torch.stack([x[b][index[b]] for b in range(len(x))])  # [B, K, D, 2]
    offsets = gather(s) - s.unsqueeze(-2)
    one = agent_link_keeping_actions(v, offsets, gather(v), seen, centres, **params)
    assert torch.equal(one, allowed)


def test_shielded_labels_are_the_experts_filtered_and_come_with_the_allowed_actions_on_both_layouts():
    envs = [RendezvousEnv(num_agents=40, batch_size=[3], seed=6, start="line", neighbours=layout, **flags)
            for layout in ("dense", "sparse") for flags in ({}, {"shield_labels": True})]
    tds = [env.reset() for env in envs]
    replaced = 0
    for _ in range(15):
        action = tds[0].get(keys.EXPERT_ACTION)  # every env driven by the plain expert
        for td in tds:
            td.set(keys.ACTION, action)
        tds = [step_mdp(env.step(td), keep_other=True) for env, td in zip(envs, tds)]
        plain, shielded = tds[0].get(keys.EXPERT_ACTION), tds[1].get(keys.EXPERT_ACTION)
        td = tds[0]
        allowed = link_keeping_actions(td.get(keys.POSITIONS), td.get(keys.VELOCITIES), td.get(keys.ADJACENCY),
                                       envs[0].action_centres, d_lim=envs[0].d_lim, **envs[0].gains.as_dict())
        assert torch.equal(shielded, nearest_allowed(plain, allowed, envs[0].action_centres))
        assert torch.equal(tds[2].get(keys.EXPERT_ACTION), plain) and torch.equal(tds[3].get(keys.EXPERT_ACTION), shielded)
        assert torch.equal(tds[1].get(keys.ALLOWED_ACTIONS), allowed)  # what the link-keeping loss reads
        assert torch.equal(tds[3].get(keys.ALLOWED_ACTIONS), allowed)
        assert keys.ALLOWED_ACTIONS not in tds[0].keys(True) and keys.ALLOWED_ACTIONS not in tds[2].keys(True)
        replaced += int((plain != shielded).sum())
    assert replaced > 0


def test_shield_labels_must_be_a_flag():
    with pytest.raises(ValueError, match="shield_labels"):
        RendezvousEnv(num_agents=5, shield_labels="yes")
