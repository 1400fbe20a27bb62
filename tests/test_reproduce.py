"""``swarm-rl reproduce``: the quick run writes every figure, finite tables and the report;
a section re-runs alone (training a missing sweep policy); the statistics are right."""

from __future__ import annotations

import json
import math
import shutil

import pytest
import torch

from swarm_rl.cli import main
from swarm_rl.reproduce import SECTIONS, assignment, comm_sweep, controller, performance
from swarm_rl.reproduce.comm_analysis import intent_alignment, opposite_observation
from swarm_rl.reproduce.snapshots import diameter_gap
from swarm_rl.reproduce.stats import t_interval, wilson_interval

pytestmark = pytest.mark.xdist_group("reproduce_quick_run")  # one worker builds the module's fixtures once

FIGURES = [
    "performance/performance.png", "snapshots/snapshots.png", "snapshots/diameters.png",
    "comm_sweep/comm_sweep.png", "comm_analysis/action_probabilities.png", "comm_analysis/intent.png",
    "assignment/trajectories.png", "assignment/performance.png", "robustness/robustness.png",
    "animations/rendezvous.gif", "animations/particle_assignment.gif",
    "controller/starts.png", "controller/assignment.png",
]
VERDICTS = ("holds", "partly", "does not hold")


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    assert main(["reproduce", "--quick", "--out", str(out), "--no-progress"]) == 0
    return out


def _section(out, name):
    return json.loads((out / name / f"{name}.json").read_text())


@pytest.mark.slow
def test_quick_run_writes_every_figure_and_the_report(quick_run):
    for figure in FIGURES:
        assert (quick_run / figure).stat().st_size > 1000, figure
    report = (quick_run / "report.md").read_text()
    for figure in FIGURES:
        assert f"({figure})" in report
    for module in SECTIONS.values():
        assert f"## {module.TITLE}" in report
    for heading in ("## Claims", "## Seeds", "## Policy files and their training configs", "## Runs, wall times and machine"):
        assert heading in report


def _check_rows(rows, policies, ks):
    for policy in policies:
        for k in ks:
            (r,) = [r for r in rows if r["policy"] == policy and r["num_agents"] == k]
            assert 0 <= r["cr_lo"] <= r["convergence_rate"] <= r["cr_hi"] <= 100
            if r["successes"]:
                assert math.isfinite(r["mean_time"]) and r["mean_time"] >= 1
            else:
                assert math.isnan(r["mean_time"])


def test_quick_tables_hold_finite_numbers_for_every_policy_and_k(quick_run):
    _check_rows(_section(quick_run, "performance")["rows"], performance.POLICIES, performance.QUICK_TRIALS)
    _check_rows(_section(quick_run, "assignment")["rows"], assignment.POLICIES, assignment.QUICK_TRIALS)
    sweep = _section(quick_run, "comm_sweep")
    assert {(r["n"], r["num_agents"]) for r in sweep["table"]} == {
        (n, k) for n in comm_sweep.SIZES for k in comm_sweep.QUICK["trials"]}
    assert all(0 <= r["cr_mean"] <= 100 for r in sweep["table"])
    for r in _section(quick_run, "comm_analysis")["results"]:
        assert 0 <= r["R"] <= 1 and 0 < r["p_value"] <= 1
    gaps = _section(quick_run, "snapshots")["diameter_gap"]
    assert gaps["centralized"] == 0 and all(math.isfinite(g) for g in gaps.values())


def test_performance_reports_the_hold_of_every_converged_policy(quick_run):
    data = _section(quick_run, "performance")
    assert data["hold_steps"] == performance.QUICK_HOLD_STEPS
    expert = [r for r in data["rows"] if r["policy"] == "centralized"]
    assert all(r["hold_rate"] == 100.0 and r["max_drift"] < 0.5 for r in expert)
    report = (quick_run / "report.md").read_text()
    assert "Hold (not a paper metric)" in report and "| 10 | 100% / " in report


def test_claims_table_has_a_computed_verdict_per_claim(quick_run):
    claims = [c for name, module in SECTIONS.items() for c in module.claims(_section(quick_run, name))]
    assert len(claims) >= 10
    assert all(c["verdict"] in VERDICTS and (quick_run / c["figure"]).is_file() for c in claims)
    report = (quick_run / "report.md").read_text()
    assert all(f"**{c['verdict']}**" in report for c in claims)


def test_controller_section_runs_each_policy_alone_and_wrapped_and_states_each_target(quick_run):
    data = _section(quick_run, "controller")
    assert data["policies"]["deployed_n25"].startswith("shield:guard:")
    assert data["policies"]["deployed_pa_n25_k20"].startswith("guard:")
    assert data["policies"]["learned_n25"].endswith(".pt") and data["policies"]["guard_hold"] == "guard:hold"
    assert set(data["starts"]) == set(controller.QUICK_STARTS)
    _check_rows(data["assignment"], controller.PA_POLICIES, controller.PA_TRIALS[1])
    report = (quick_run / "report.md").read_text()
    assert "| target | measured | verdict |" in report
    assert all(f"| {t['target']} | {t['figure']} | **{t['verdict']}** |" in report for t in controller.targets(data))


def _row(policy, k, cr=100.0, mean=10.0, **extra):
    return {"policy": policy, "num_agents": k, "convergence_rate": cr, "mean_time": mean, "trials": 20, **extra}


def _controller_data(*, ring_cr=100.0, ring_time=11.0, hold=100.0, p95=14.0, pa50_time=14.0, hold_pa=20.0,
                     pa100_cr=None):
    """Rows where every target holds for every controller but those the arguments change (for
    ``deployed_n25`` and ``deployed_pa_n25``; ``pa100_cr``: a K = 100 particle-assignment
    row of every controller with that CR)."""
    rv, deployed = controller.RV_CONTROLLERS, "deployed_n25"
    starts = {"disc": [_row("centralized", 50), *(_row(p, 50, mean=10.5) for p in rv)],
              "ring": [_row("centralized", 50), *(_row(p, 50, cr=ring_cr if p == deployed else 100.0,
                                                        mean=ring_time if p == deployed else 11.0) for p in rv)]}
    hold_rows = [_row("centralized", 100, hold_rate=100.0, p95_time=10.0),
                 *(_row(p, 100, hold_rate=hold if p == deployed else 100.0, p95_time=p95 if p == deployed else 14.0)
                   for p in rv)]
    size = [_row("centralized", 500), *(_row(p, 500, cr=92.0) for p in rv)]
    assignment = [_row("centralized", k) for k in (10, 20, 50)]
    assignment += [_row(p, k, mean=12.0) for p in controller.PA_CONTROLLERS for k in (10, 20)]
    assignment += [_row(p, 50, cr=91.0 if p == "deployed_pa_n25" else 99.0,
                        mean=pa50_time if p == "deployed_pa_n25" else 14.0) for p in controller.PA_CONTROLLERS]
    assignment += [_row("guard_hold", k, cr=90.0, mean=hold_pa) for k in (10, 20, 50)]
    if pa100_cr is not None:
        assignment += [_row("centralized", 100), _row("guard_hold", 100, cr=80.0, mean=40.0),
                       *(_row(p, 100, cr=pa100_cr, mean=30.0) for p in controller.PA_CONTROLLERS)]
    return {"starts": starts, "hold": hold_rows, "hold_steps": 300, "size": size, "assignment": assignment}


def _verdict(data, start):
    (target,) = [t for t in controller.targets(data) if t["target"].startswith(start)]
    return target["verdict"]


def test_controller_targets_are_met_only_where_every_cell_passes():
    assert {t["verdict"] for t in controller.targets(_controller_data())} == {"met"}
    assert _verdict(_controller_data(ring_cr=90.0), "deployed_n25, start families") == "missed"
    assert _verdict(_controller_data(ring_cr=90.0), "learned_n25, start families") == "met"  # each controller alone
    assert _verdict(_controller_data(ring_time=13.5), "deployed_n25, start families") == "missed"  # 1.35x the expert
    assert _verdict(_controller_data(hold=94.0), "deployed_n25, hold") == "missed"
    assert _verdict(_controller_data(p95=15.5), "deployed_n25, tail") == "missed"  # > 1.5x the expert's mean 10
    late = _controller_data(pa50_time=16.0)  # 1.6x the expert at K = 50
    assert _verdict(late, "Particle assignment, deployed_pa_n25: CR >= 90%") == "missed"
    assert _verdict(late, "Particle assignment, deployed_pa_n25: CR >= 95%") == "met"  # K <= 20 untouched
    assert _verdict(late, "Particle assignment, deployed_pa_n25_k20: CR >= 90%") == "met"
    assert _verdict(_controller_data(), "deployed_n25, size: CR >= 90% at K = 500") == "met"
    fast_control = _controller_data(hold_pa=13.0)  # the hold policy behind the guard faster at K = 10 and 20
    assert _verdict(fast_control, "Particle assignment, learned_pa_n25: beats guard:hold") == "missed"
    assert _verdict(_controller_data(), "Particle assignment, learned_pa_n25: beats guard:hold") == "met"
    # K above the large group's (K = 100) is reported, not held to its bar, but must beat the control
    beyond = _controller_data(pa100_cr=85.0)
    assert _verdict(beyond, "Particle assignment, learned_pa_n25: CR >= 90% within 1.5x at K = [50]") == "met"
    assert _verdict(beyond, "Particle assignment, learned_pa_n25: beats guard:hold") == "met"
    assert _verdict(_controller_data(pa100_cr=75.0), "Particle assignment, learned_pa_n25: beats guard:hold") == "missed"


@pytest.mark.slow
def test_one_section_reruns_alone_and_trains_a_missing_sweep_policy(quick_run, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(quick_run, out)
    empty = tmp_path / "no_sweep"
    code = main(["reproduce", "--quick", "--out", str(out), "--sections", "comm_analysis",
                 "--sweep-dir", str(empty), "--no-progress"])
    assert code == 0
    assert (out / "comm_sweep" / "checkpoints" / "rendezvous_n2_seed0.pt").is_file()
    assert not empty.exists()  # quick mode never writes into the sweep folder
    (info,) = _section(out, "comm_analysis")["checkpoints"]
    assert info["config"]["train"]["iterations"] == comm_sweep.QUICK["iterations"]
    assert "## Rendezvous performance against K" in (out / "report.md").read_text()  # other sections kept


def test_unknown_section_is_an_error_naming_it(tmp_path, capsys):
    assert main(["reproduce", "--quick", "--out", str(tmp_path), "--sections", "robustnes"]) == 2
    assert "robustnes" in capsys.readouterr().err


def test_wilson_interval_matches_known_values():
    assert wilson_interval(0, 10) == pytest.approx((0.0, 27.75), abs=0.01)
    assert wilson_interval(5, 10) == pytest.approx((23.66, 76.34), abs=0.01)
    assert wilson_interval(7, 7)[1] == pytest.approx(100.0)


@pytest.mark.parametrize("trials", [3, 25, 50])
def test_wilson_interval_contains_the_rate_exactly_at_zero_and_all(trials):
    lo, hi = wilson_interval(0, trials)
    assert lo == 0.0 < hi
    lo, hi = wilson_interval(trials, trials)
    assert lo < hi == 100.0


def test_t_interval_uses_the_student_quantile():
    lo, hi = t_interval(10.0, 2.0, 5)
    assert (hi - lo) / 2 == pytest.approx(2.776445 * 2.0 / math.sqrt(5), rel=1e-5)
    assert all(math.isnan(v) for v in t_interval(10.0, 0.0, 1))


def _rotated_dq(channels, sectors, turn, sign):
    """dq that raises the ring action nearest to the inflow direction rotated by ``turn``."""
    c1, c2 = torch.meshgrid(channels, channels, indexing="ij")
    direction = sign * torch.atan2(c2, c1) + turn
    angles = torch.arange(sectors) * (2 * math.pi / sectors)
    ring = torch.cos(direction.unsqueeze(-1) - angles)  # [G, G, S]
    return torch.cat([torch.zeros(*ring.shape[:2], 1), ring], dim=-1)


@pytest.mark.parametrize("sign", [1, -1])
def test_intent_alignment_finds_a_rotation_or_reflection(sign):
    channels = torch.linspace(-2, 2, 13)
    dq = _rotated_dq(channels, 8, turn=1.0, sign=sign)
    stats = intent_alignment(dq, channels, min_radius=0.5, generator=torch.Generator().manual_seed(0), permutations=99)
    assert stats["R"] > 0.95 and stats["sign"] == sign and stats["distinct_actions"] == 8
    assert stats["p_value"] <= 0.03


def test_intent_alignment_of_unrelated_probabilities_is_low():
    channels = torch.linspace(-2, 2, 13)
    dq = torch.rand(13, 13, 9, generator=torch.Generator().manual_seed(1))
    stats = intent_alignment(dq, channels, min_radius=0.5, generator=torch.Generator().manual_seed(0), permutations=99)
    assert stats["R"] < 0.3


def test_opposite_observation_puts_one_neighbour_in_each_opposite_sector():
    obs = opposite_observation(9, 3)
    assert obs.tolist() == [0, 0, 0, 1, 0, 0, 0, 1, 0]


def test_diameter_gap_is_zero_for_equal_curves_and_pads_the_shorter():
    d = torch.tensor([[3.0, 2.0, 1.0], [2.0, 1.0, 0.5]]).T  # [T=3, B=2]
    assert diameter_gap(d, d, horizon=2) == 0
    short = d[:2]
    assert diameter_gap(short, d, horizon=2) == pytest.approx((1.0 + 0.5) / 6)  # row 2 padded with row 1


def test_the_controller_targets_come_from_their_file(tmp_path):
    from swarm_rl.reproduce.controller import TARGETS_FILE, load_targets

    goal = load_targets()
    assert goal["starts_min"] == 95 and goal["size_min"] == {200: 95, 500: 90} and TARGETS_FILE.is_file()
    broken = tmp_path / "targets.yaml"
    broken.write_text("hold_min: 95\n")
    with pytest.raises(ValueError, match="missing target field 'starts_min'"):
        load_targets(broken)


def test_labelled_policies_name_the_observation_blocks_their_files_read(tmp_path):
    from swarm_rl.io.checkpoint import env_params, policy_payload, save_atomic
    from swarm_rl.modules.policy import DistributedPolicyNet
    from swarm_rl.reproduce.common import LabelledPolicies, evaluate_labelled
    from swarm_rl.tasks import make_env

    env = make_env("rendezvous", num_agents=4, batch_size=[1], observe=["agent_ranges", "previous_action"])
    net = DistributedPolicyNet(obs_dim=env.observation_dim, num_bins=9, comm_size=2, hidden=[8],
                               block_scales=env.observation_scales)
    path = save_atomic(policy_payload(task="rendezvous", net=net, env_params=env_params(env), config=None),
                       tmp_path / "blocks.pt")
    policies = LabelledPolicies({"mine": path, "wrapped": f"shield:{path}", "expert": "centralized"})
    assert policies.observation("mine", "expert") == {"observe": ["agent_ranges", "previous_action"]}
    assert policies.observation("wrapped") == policies.observation("mine") and policies.observation("expert") == {}
    rows = evaluate_labelled(task="rendezvous", policies={"mine": path}, trials_per_k={4: 2}, seed=0, progress=False)
    assert rows[0]["policy"] == "mine" and rows[0]["trials"] == 2
    # files that read other blocks in one table: separate runs from the same starts
    plain_env = make_env("rendezvous", num_agents=4, batch_size=[1])
    plain = save_atomic(policy_payload(task="rendezvous", net=DistributedPolicyNet(
        obs_dim=plain_env.observation_dim, num_bins=9, comm_size=2, hidden=[8]), env_params=env_params(plain_env),
        config=None), tmp_path / "plain.pt")
    both = {"expert": "centralized", "mine": path, "plain": plain}
    common = dict(task="rendezvous", seed=0, progress=False, env_kwargs={"horizon": 30})
    mixed = evaluate_labelled(policies=both, trials_per_k={5: 3, 4: 2}, **common)
    assert [(r["num_agents"], r["policy"]) for r in mixed] == [(k, p) for k in (5, 4) for p in both]
    for label in both:
        alone = evaluate_labelled(policies={label: both[label]}, trials_per_k={5: 3, 4: 2}, **common)
        assert [r for r in mixed if r["policy"] == label] == alone
    # the same starts in every run: the expert's rows do not change when its env has the blocks
    expert_with_blocks = evaluate_labelled(policies={"expert": "centralized"}, trials_per_k={5: 3, 4: 2}, **{
        **common, "env_kwargs": {"horizon": 30, "observe": ["agent_ranges", "previous_action"]}})
    assert [r for r in mixed if r["policy"] == "expert"] == expert_with_blocks


def test_the_scaling_claims_name_the_sizes_the_policy_was_trained_on():
    assert performance.training_sizes({"env": {"num_agents": 10}}) == [10]
    assert performance.training_sizes({"env": {"num_agents": 10, "mix": [{"num_agents": 50}, {"start": "ring"}]}}) == [10, 50]
    assert performance.training_sizes({}) == []
