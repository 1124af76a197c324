"""ORCA baselines: the (v, w) conversion exactly, the feasible forward speed, and roll-outs."""

import math

import numpy as np
import pytest

from hnrn_core.config import WorldConfig
from hnrn_core.policies.orca import (PAPER, feasible_forward_speed, holonomic_to_action, make_orca_paper,
                                     make_orca_tuned, obstacle_polygons)
from hnrn_core.policies.registry import make_policy
from hnrn_core.rollout import run_scenario
from hnrn_core.scenarios.base import Obstacles

CFG = WorldConfig()


def test_holonomic_to_action_exact():
    u = np.array([[1.0, 0.0], [0.5, 0.5], [0.0, 1.0], [-1.0, 0.0], [0.0, 0.0], [math.cos(0.2), math.sin(0.2)]])
    yaw = np.zeros(6)
    a = holonomic_to_action(u, yaw, CFG, heading_gain=2.0)
    expected = np.array([
        [1.0, 0.0],  # straight ahead
        [0.5, 1.0],  # 45 deg left: v = |u| cos(pi/4) = 0.5, w = 2 * pi/4 clipped to 1
        [0.0, 1.0],  # 90 deg left: turn on the spot
        [0.0, -1.0],  # behind (error wraps to -pi): no reverse, turn
        [0.0, 0.0],  # asked to stand still
        [math.cos(0.2), 0.4],  # 0.2 rad: w = 2 * 0.2
    ])
    np.testing.assert_allclose(a, expected, atol=1e-12)


def test_holonomic_to_action_uses_heading_and_scales_by_limits():
    cfg = WorldConfig(v_max_mps=0.5, w_max_rps=2.0)
    a = holonomic_to_action(np.array([[0.0, 0.4]]), np.array([math.pi / 2]), cfg, heading_gain=1.0)
    np.testing.assert_allclose(a, [[0.8, 0.0]], atol=1e-12)  # 0.4 m/s along the heading = 0.8 of v_max


def test_feasible_forward_speed_bounds():
    h = np.array([1.0, 0.0])
    # allowed: det(d, p - s h) <= 0; with d = (0, 1), p = (0.3, 0): s <= 0.3
    assert feasible_forward_speed([((0.0, 1.0), (0.3, 0.0))], h, 1.0) == pytest.approx(0.3, abs=1e-3)
    # d = (0, -1): s >= 0.3, the largest allowed is the cap
    assert feasible_forward_speed([((0.0, -1.0), (0.3, 0.0))], h, 1.0) == pytest.approx(1.0)
    # s <= 0.3 and s >= 0.6: nothing allowed; the least-violating s is in between
    s = feasible_forward_speed([((0.0, 1.0), (0.3, 0.0)), ((0.0, -1.0), (0.6, 0.0))], h, 1.0)
    assert 0.3 <= s <= 0.6
    assert feasible_forward_speed([], h, 0.7) == pytest.approx(0.7)


def test_orca_velocity_satisfies_its_own_lines():
    """pyrvo returns a line as (direction, point); ORCA's own answer must satisfy every line
    (pairs of agents apart and slow, so that the linear program is feasible)."""
    pyrvo = pytest.importorskip("pyrvo")
    rng = np.random.default_rng(0)
    checked = 0
    for _ in range(40):
        pos = rng.uniform(-2, 2, (2, 2))
        if np.hypot(*(pos[0] - pos[1])) < 0.8:
            continue
        sim = pyrvo.RVOSimulator(0.1, 4.0, 10, 2.0, 1.0, 0.3, 1.0)
        for p in pos:
            k = sim.add_agent((float(p[0]), float(p[1])))
            sim.set_agent_velocity(k, tuple(float(x) for x in rng.uniform(-0.5, 0.5, 2)))
            sim.set_agent_pref_velocity(k, tuple(float(x) for x in rng.uniform(-0.5, 0.5, 2)))
        sim.do_step()
        for k in range(2):
            v = sim.get_agent_velocity(k)
            for j in range(sim.get_agent_num_orca_lines(k)):
                d, p = sim.get_agent_orca_line(k, j)
                assert math.hypot(*d) == pytest.approx(1.0, abs=1e-5)
                assert d[0] * (p[1] - v.y) - d[1] * (p[0] - v.x) <= 1e-4
                checked += 1
    assert checked > 20


def test_obstacle_polygons_orientation():
    polys = obstacle_polygons(Obstacles(circles=[[1.0, 1.0, 0.3]], boxes=[[0.0, 0.0, 0.5, 0.2, 0.3]]), 6.0)
    assert len(polys) == 3

    def area(poly):
        x, y = np.array(poly).T
        return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))

    assert area(polys[0]) > 0 and area(polys[1]) > 0  # obstacles counter-clockwise
    assert area(polys[2]) < 0  # the arena bound clockwise (RVO2's "negative" obstacle)
    # the circle's polygon contains the circle
    assert min(math.hypot(x - 1.0, y - 1.0) for x, y in polys[1]) >= 0.3


def test_paper_parameters():
    assert (PAPER.max_speed_mps, PAPER.max_neighbors, PAPER.neighbor_dist_m, PAPER.radius_m, PAPER.time_horizon_s) == (
        1.0, 10, 2.0, 0.5, 0.1)
    assert make_policy("orca-paper").name == "orca-paper"


def test_orca_tuned_circle4_reaches_every_target():
    for seed in (0, 1):
        m = run_scenario("circle-4", make_orca_tuned(), seed=seed).metrics
        assert m.success and m.collision_rate == 0.0


def test_orca_paper_circle2_reaches_every_target():
    m = run_scenario("circle-2", make_orca_paper(), seed=0).metrics
    assert m.success and m.collision_rate == 0.0


def test_orca_tuned_sees_obstacles():
    """With the map (set_scenario) no robot touches a static obstacle in obstacles-8."""
    res = run_scenario("obstacles-8", make_orca_tuned(), seed=3)
    assert res.metrics.collision_rate == 0.0
    assert res.metrics.robot_success_rate >= 0.75
