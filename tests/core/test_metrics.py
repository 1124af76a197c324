"""Episode metrics on hand-made episodes, their aggregation, and one real roll-out."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hnrn_core.metrics import AGGREGATED, aggregate, episode_metrics
from hnrn_core.policies.target import TargetPolicy
from hnrn_core.rollout import run_scenario


def mixed_episode():
    # robot 0 arrives at step 60 (6 s) after 5.5 m for a 5 m straight line,
    # robot 1 arrives at step 100 (10 s) after 8.4 m for 8 m, robot 2 collides at step 20
    return episode_metrics(arrived=[True, True, False], collided=[False, False, True], done_step=[60, 100, 20],
                           path_length_m=[5.5, 8.4, 2.0], straight_m=[5.0, 8.0, 3.0], dt_s=0.1, v_max=1.0, steps=600)


def test_mixed_episode_exact_values():
    m = mixed_episode()
    assert m.n_robots == 3 and m.steps == 600
    assert m.success is False
    assert m.collision_rate == pytest.approx(1 / 3)
    assert m.timeout_rate == 0.0
    assert m.robot_success_rate == pytest.approx(2 / 3)
    assert math.isnan(m.time_spent_s)
    assert m.path_length_m == pytest.approx((5.5 + 8.4) / 2)
    assert m.extra_time_s == pytest.approx(((6.0 - 5.0) + (10.0 - 8.0)) / 2)
    assert m.mean_speed_mps == pytest.approx((5.5 / 6.0 + 8.4 / 10.0) / 2)


def test_successful_episode_time_is_the_last_arrival():
    m = episode_metrics([True, True], [False, False], [30, 45], [3.0, 4.4], [2.9, 4.0], 0.1, 0.5, 45)
    assert m.success is True and m.collision_rate == 0.0 and m.timeout_rate == 0.0 and m.robot_success_rate == 1.0
    assert m.time_spent_s == pytest.approx(4.5)
    assert m.extra_time_s == pytest.approx(((3.0 - 2.9 / 0.5) + (4.5 - 4.0 / 0.5)) / 2)
    assert m.mean_speed_mps == pytest.approx((3.0 / 3.0 + 4.4 / 4.5) / 2)


def test_timeout_and_lost_robots_count_as_timeouts():
    m = episode_metrics([False, False, True, False], [False, True, False, False], [-1, 12, 40, 33],
                        [1.0, 1.0, 3.0, 2.0], [5.0, 5.0, 3.0, 5.0], 0.1, 1.0, 600)
    assert m.timeout_rate == pytest.approx(0.5)  # robot 0 ran out of time, robot 3 was lost
    assert m.collision_rate == pytest.approx(0.25) and m.robot_success_rate == pytest.approx(0.25)
    assert m.path_length_m == pytest.approx(3.0)


def test_nobody_arrived_gives_nan_means():
    m = episode_metrics([False], [True], [5], [0.5], [4.0], 0.1, 1.0, 5)
    assert math.isnan(m.path_length_m) and math.isnan(m.extra_time_s) and math.isnan(m.mean_speed_mps)
    assert m.collision_rate == 1.0 and not m.success


def test_aggregate_means_stds_and_nan_handling():
    good = episode_metrics([True, True], [False, False], [30, 50], [3.0, 5.0], [3.0, 5.0], 0.1, 1.0, 50)
    bad = mixed_episode()
    agg = aggregate([good, bad])
    assert agg["episodes"] == 2 and agg["n_robots"] == 2
    assert agg["success_rate"] == pytest.approx(0.5) and agg["success_rate_std"] == pytest.approx(0.5)
    assert agg["collision_rate"] == pytest.approx(1 / 6)
    assert agg["collision_rate_std"] == pytest.approx(1 / 6)
    assert agg["time_spent_s"] == pytest.approx(5.0) and agg["time_spent_s_std"] == 0.0  # the failed episode is left out
    assert agg["path_length_m"] == pytest.approx((4.0 + 6.95) / 2)
    assert set(AGGREGATED) | {k + "_std" for k in AGGREGATED} | {"episodes", "n_robots"} == set(agg)


def test_aggregate_all_nan_column_stays_nan_and_empty_fails():
    agg = aggregate([episode_metrics([False], [True], [5], [0.5], [4.0], 0.1, 1.0, 5)])
    assert math.isnan(agg["time_spent_s"]) and math.isnan(agg["time_spent_s_std"])
    with pytest.raises(ValueError):
        aggregate([])


def test_single_robot_roll_out_reaches_its_target():
    res = run_scenario("random-1", TargetPolicy(), seed=2, record=True)
    m, st = res.metrics, res.world.state
    straight = float(np.hypot(*(st.goal[0] - res.trajectory.poses[0][0, :2])))
    assert m.success and m.collision_rate == 0.0
    assert m.time_spent_s == pytest.approx(st.done_step[0] * 0.1)
    # the target controller drives (nearly) straight: path about the straight line minus the 0.3 m tolerance
    assert straight - 0.3 - 1e-9 <= m.path_length_m <= straight + 1.0
    assert m.steps == st.done_step[0] == len(res.trajectory.commands)
