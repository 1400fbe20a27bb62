import math

import pytest
import torch

from swarm_rl.tasks import RendezvousEnv
from swarm_rl.evaluation import run_episodes
from swarm_rl.evaluation.hold import hold_outcome, summarize_hold
from swarm_rl.tasks import make_policy

T, HOLD = 16, 5  # recorded states (step 0 = reset), window length


def _trajectories():
    """Five hand-built trials over T states: goal flags [T, 5], centroids [T, 5, 2], times [5]."""
    goal = torch.zeros(T, 5, dtype=torch.bool)
    centroids = torch.zeros(T, 5, 2)
    goal[3:, 0] = True  # meets at 3 and stays: held
    centroids[:, 0] = torch.tensor([1.0, -2.0])
    goal[4:, 1] = True  # meets at 4, stays met, but drives away at 0.3 per step
    centroids[4:, 1, 0] = 0.3 * torch.arange(T - 4)
    goal[2:, 2] = True  # meets at 2, breaks apart at 5, meets again at 6
    goal[5, 2] = False
    # trial 3 never meets
    goal[6:12, 4] = True  # meets at 6, breaks apart at 12, after its window 6..11
    centroids[6:, 4, 1] = 0.1 * torch.arange(T - 6)  # drifts 0.5 over the window: at the limit
    times = torch.tensor([3.0, 4.0, 2.0, math.nan, 6.0])
    return goal, centroids, times


def test_only_swarms_that_stay_met_and_in_place_hold():
    hold = hold_outcome(*_trajectories(), hold_steps=HOLD, drift_limit=0.5)
    assert hold.held.tolist() == [True, False, False, False, True]
    assert hold.met.tolist() == [True, True, False, False, True]
    expected = torch.tensor([0.0, 0.3 * HOLD, 0.0, math.nan, 0.5])
    torch.testing.assert_close(hold.drift, expected, equal_nan=True)


def test_a_smaller_drift_limit_fails_the_swarm_at_the_limit():
    hold = hold_outcome(*_trajectories(), hold_steps=HOLD, drift_limit=0.45)
    assert hold.held.tolist() == [True, False, False, False, False]


def test_a_longer_window_catches_a_later_break_up():
    goal, centroids, times = _trajectories()
    hold = hold_outcome(goal, centroids, times, hold_steps=7, drift_limit=1.0)
    assert hold.held[4].item() is False and hold.met[4].item() is False


def test_hold_summary_counts_converged_trials_only():
    row = summarize_hold(hold_outcome(*_trajectories(), hold_steps=HOLD, drift_limit=0.5))
    assert row["hold_rate"] == 50.0 and row["met_rate"] == 75.0  # of 4 converged trials
    assert row["median_drift"] == pytest.approx(0.0) and row["max_drift"] == pytest.approx(1.5)
    assert all(math.isnan(v) for v in summarize_hold(None).values())
    goal, centroids, _ = _trajectories()
    never = hold_outcome(goal, centroids, torch.full((5,), math.nan), hold_steps=HOLD, drift_limit=0.5)
    assert all(math.isnan(v) for v in summarize_hold(never).values())


def test_a_recording_shorter_than_a_window_is_an_error():
    goal, centroids, times = _trajectories()
    with pytest.raises(ValueError, match="ends before the hold window"):
        hold_outcome(goal[:10], centroids[:10], times, hold_steps=HOLD, drift_limit=0.5)
    with pytest.raises(ValueError, match="hold_steps"):
        hold_outcome(goal, centroids, times, hold_steps=0, drift_limit=0.5)


def test_hold_window_runs_past_the_horizon_without_changing_goal_times():
    horizon, hold_steps = 7, 40
    def run(**kwargs):  # the same nine starts every time
        env = RendezvousEnv(num_agents=6, batch_size=[9], seed=2, horizon=horizon, expert_labels=False)
        return run_episodes(env, make_policy("centralized", env), **kwargs)

    plain, held = run(), run(hold_steps=hold_steps)
    assert plain.goal is None and plain.centroids is None
    torch.testing.assert_close(held.times, plain.times, equal_nan=True)
    assert plain.success.any() and not plain.success.all()  # some trials meet after the horizon
    last = int(held.times[held.success].max())
    assert held.goal.shape == (last + hold_steps + 1, 9) and held.centroids.shape == (last + hold_steps + 1, 9, 2)
    assert held.goal.shape[0] > horizon + 1
    hold = hold_outcome(held.goal, held.centroids, held.times, hold_steps=hold_steps, drift_limit=0.5)
    assert hold.held[held.success].all() and not hold.held[~held.success].any()
    with pytest.raises(ValueError, match="hold_steps"):
        run(hold_steps=-1)
