"""The fault sweep behind the robustness figures."""

import math

from swarm_rl.evaluation.robustness import compare, degradation, fault_sweep, plot_fault_sweep


def _row(policy, fault, level, cr, t):
    return {"policy": policy, "fault": fault, "level": level, "convergence_rate": cr, "mean_time": t}


def test_fault_sweep_gives_one_finite_row_per_fault_level_and_policy(tmp_path):
    levels = {"message_dropout": (0.0, 1.0), "agent_failure": (0.0, 0.4)}
    rows = fault_sweep(policies=["centralized", "checkpoints/rendezvous_n25.pt"], num_agents=6, trials=2,
                       levels=levels, progress=False)
    assert [(r["fault"], r["level"]) for r in rows][::2] == [(f, v) for f, vs in levels.items() for v in vs]
    assert all(math.isfinite(r["convergence_rate"]) for r in rows)
    expert = [r for r in rows if r["policy"] == "centralized" and r["fault"] == "message_dropout"]
    assert expert[0]["mean_time"] == expert[1]["mean_time"]  # the expert sends no messages
    assert plot_fault_sweep(rows, tmp_path / "robustness.png").stat().st_size > 0


def test_compare_reads_the_convergence_drop_then_the_time_growth():
    rows = [
        _row("learned", "message_dropout", 0.0, 100, 10), _row("learned", "message_dropout", 1.0, 90, 12),
        _row("circumcenter", "message_dropout", 0.0, 100, 11), _row("circumcenter", "message_dropout", 1.0, 100, 11),
        _row("learned", "visibility", 1.0, 100, 10), _row("learned", "visibility", 0.8, 99, 11),
        _row("circumcenter", "visibility", 1.0, 80, 10), _row("circumcenter", "visibility", 0.8, 80, 15),
        _row("learned", "agent_failure", 0.0, 100, 10), _row("learned", "agent_failure", 0.3, 100, 10.2),
        _row("circumcenter", "agent_failure", 0.0, 60, 20), _row("circumcenter", "agent_failure", 0.3, 60, 20),
    ]
    verdicts = {c["fault"]: c["verdict"] for c in compare(rows, "learned")}
    assert verdicts == {"message_dropout": "less gracefully than", "visibility": "more gracefully than",
                        "agent_failure": "about as gracefully as"}
    assert degradation(rows, "learned", "message_dropout")["cr_drop"] == 10
