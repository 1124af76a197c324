"""The fast world: unicycle arcs, command limits, arrival, collisions, done robots."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from hnrn_core.config import WorldConfig
from hnrn_core.scenarios import Obstacles, Scenario
from hnrn_core.world import World, integrate_unicycle



def make_world(starts, yaws=None, goals=None, radii=None, circles=(), boxes=(), config=None) -> World:
    starts = np.asarray(starts, float).reshape(-1, 2)
    n = starts.shape[0]
    yaws = np.zeros(n) if yaws is None else yaws
    goals = np.tile([[5.5, -5.5]], (n, 1)) if goals is None else goals
    radii = np.full(n, 0.225) if radii is None else radii
    sc = Scenario("test", 0, starts, yaws, goals, radii, Obstacles(circles=np.array(circles, float), boxes=np.array(boxes, float)))
    return World(sc, config)


# ---- kinematics ----------------------------------------------------------------------

def test_arc_against_closed_form():
    x, y, yaw = integrate_unicycle(np.array([0.0]), np.array([0.0]), np.array([0.0]), np.array([1.0]), np.array([1.0]), 0.1)
    assert x[0] == pytest.approx(math.sin(0.1), abs=1e-15)
    assert y[0] == pytest.approx(1.0 - math.cos(0.1), abs=1e-15)
    assert yaw[0] == pytest.approx(0.1, abs=1e-15)


def test_arc_from_any_heading_against_closed_form():
    x0, y0, th, v, w, dt = 1.0, -2.0, 2.5, 0.7, -0.8, 0.1
    x, y, yaw = integrate_unicycle(*(np.array([a]) for a in (x0, y0, th, v, w)), dt)
    r = v / w
    assert x[0] == pytest.approx(x0 + r * (math.sin(th + w * dt) - math.sin(th)), abs=1e-14)
    assert y[0] == pytest.approx(y0 - r * (math.cos(th + w * dt) - math.cos(th)), abs=1e-14)
    assert yaw[0] == pytest.approx(th + w * dt, abs=1e-14)


def test_tiny_turn_rate_is_as_precise_as_a_straight_line():
    """|w| = 1e-7 rad/s bends a 0.1 m step by 5e-10 m: the result must show exactly that."""
    x, y, yaw = integrate_unicycle(np.array([0.0]), np.array([0.0]), np.array([0.0]), np.array([1.0]), np.array([1e-7]), 0.1)
    assert x[0] == pytest.approx(0.1, abs=1e-15)
    assert y[0] == pytest.approx(0.5 * 1e-7 * 0.1 ** 2, abs=1e-17)


def test_straight_line_and_turn_in_place():
    x, y, yaw = integrate_unicycle(np.array([0.0, 1.0]), np.array([0.0, 1.0]), np.array([math.pi / 2, 0.0]),
                                   np.array([1.0, 0.0]), np.array([0.0, 1.0]), 0.1)
    np.testing.assert_allclose([x[0], y[0], yaw[0]], [0.0, 0.1, math.pi / 2], atol=1e-15)
    np.testing.assert_allclose([x[1], y[1], yaw[1]], [1.0, 1.0, 0.1], atol=1e-15)


@settings(max_examples=100)
@given(st.floats(-3, 3), st.floats(-math.pi, math.pi), st.floats(-1, 1), st.floats(-1, 1))
@example(0.0, 2.0, 1.0, 1.192092896e-07)  # small nonzero turn rates: the v / w form lost digits here
@example(0.0, -1.0, 1.0, -1e-12)
@example(0.5, 0.3, -1.0, 1e-5)
def test_arcs_compose_exactly(x0, th, v, w):
    """Ten steps of dt/10 land where one step of dt does: the integration is exact, not Euler."""
    one = integrate_unicycle(np.array([x0]), np.array([0.0]), np.array([th]), np.array([v]), np.array([w]), 0.1)
    s = (np.array([x0]), np.array([0.0]), np.array([th]))
    for _ in range(10):
        s = integrate_unicycle(*s, np.array([v]), np.array([w]), 0.01)
    np.testing.assert_allclose(s[0], one[0], rtol=0, atol=1e-13)
    np.testing.assert_allclose(s[1], one[1], rtol=0, atol=1e-13)
    assert abs(math.remainder(s[2][0] - one[2][0], 2 * math.pi)) < 1e-13


def test_full_circle_returns_home_and_yaw_stays_wrapped():
    w = make_world([[0.0, 0.0]])
    steps = int(round(2 * math.pi / (1.0 * 0.1)))
    for _ in range(3 * steps):
        w.step([[0.5, 1.0]])
        assert -math.pi <= w.state.yaw[0] < math.pi
    assert np.hypot(w.state.x[0], w.state.y[0]) < 0.05 * 3  # 2 pi is not a whole number of steps
    assert w.state.path_length_m[0] == pytest.approx(0.5 * 0.1 * 3 * steps)


def test_commands_are_clipped_to_the_limits():
    a, b = make_world([[0.0, 0.0]]), make_world([[0.0, 0.0]])
    a.step([[5.0, -7.0]])
    b.step([[1.0, -1.0]])
    np.testing.assert_array_equal(a.state.pose(), b.state.pose())
    assert a.state.v[0] == 1.0 and a.state.w[0] == -1.0
    cfg = WorldConfig(v_max_mps=0.5, w_max_rps=0.25)
    c = make_world([[0.0, 0.0]], config=cfg)
    c.step([[3.0, 3.0]])
    assert (c.state.v[0], c.state.w[0]) == (0.5, 0.25)


@pytest.mark.parametrize("bad, message", [(np.zeros((2, 2)), "shape"), (np.zeros(2), "shape"), ([[np.nan, 0.0]], "NaN")])
def test_bad_commands_fail_loudly(bad, message):
    w = make_world([[0.0, 0.0]])
    with pytest.raises(ValueError, match=message):
        w.step(bad)


# ---- arrival ---------------------------------------------------------------------------

def test_arrival_within_0_3_m():
    w = make_world([[0.0, 0.0]], goals=[[0.35, 0.0]])
    w.step([[0.1, 0.0]])  # now 0.34 m away
    assert not w.state.arrived[0]
    w.step([[0.1, 0.0]])  # 0.33
    w.step([[0.2, 0.0]])  # 0.31
    assert not w.state.arrived[0]
    ev = w.step([[0.2, 0.0]])  # 0.29 < 0.3
    assert w.state.arrived[0] and list(ev.arrived) == [0] and w.state.done_step[0] == 4
    assert w.state.v[0] == 0.0 and w.state.w[0] == 0.0


def test_arrival_is_strictly_inside_the_tolerance():
    w = make_world([[0.0, 0.0]], goals=[[0.5, 0.0]])
    w.step([[1.0, 0.0]])
    w.step([[1.0, 0.0]])
    assert 0.5 - w.state.x[0] == 0.3  # exactly at the tolerance: not yet
    assert not w.state.arrived[0]
    w.step([[0.01, 0.0]])
    assert w.state.arrived[0]


# ---- collisions ------------------------------------------------------------------------

def test_robot_robot_contact_at_sum_of_radii():
    assert make_world([[0.0, 0.0], [0.44, 0.0]]).collisions().tolist() == [True, True]
    assert make_world([[0.0, 0.0], [0.46, 0.0]]).collisions().tolist() == [False, False]
    assert make_world([[0.0, 0.0], [0.35, 0.0]], radii=np.array([0.1, 0.2])).collisions().tolist() == [False, False]
    assert make_world([[0.0, 0.0], [0.29, 0.0]], radii=np.array([0.1, 0.2])).collisions().tolist() == [True, True]


def test_wall_contact():
    assert make_world([[5.8, 0.0], [0.0, -5.7], [5.7, 5.7]]).collisions().tolist() == [True, False, False]
    assert make_world([[0.0, -5.78]]).collisions().tolist() == [True]


def test_circle_obstacle_contact():
    circles = [[1.0, 0.0, 0.5]]
    assert make_world([[0.3, 0.0]], circles=circles).collisions()[0]
    assert not make_world([[0.2, 0.0]], circles=circles).collisions()[0]


def test_rotated_box_contact():
    diamond = [[0.0, 0.0, 1.0, 1.0, math.pi / 4]]  # corner at (sqrt 2, 0)
    corner = math.sqrt(2.0)
    assert make_world([[corner + 0.2, 0.0]], boxes=diamond).collisions()[0]
    assert not make_world([[corner + 0.25, 0.0]], boxes=diamond).collisions()[0]
    assert not make_world([[0.0, corner + 0.25]], boxes=diamond).collisions()[0]
    # the slanted face x + y = sqrt 2: (0.85, 0.85) is 0.20 m from it, (0.9, 0.9) 0.27 m
    # (an unrotated box of the same size would contain both points)
    assert make_world([[0.85, 0.85]], boxes=diamond).collisions()[0]
    assert not make_world([[0.9, 0.9]], boxes=diamond).collisions()[0]


def test_collision_during_a_step_stops_the_robot():
    w = make_world([[0.0, 0.0], [0.6, 0.0]], goals=[[-5.0, 0.0], [5.0, 5.0]])
    ev = w.step([[1.0, 0.0], [0.0, 0.0]])  # robot 0 moves to 0.1: 0.5 m apart
    assert ev.collided.size == 0
    ev = w.step([[1.0, 0.0], [0.0, 0.0]])  # 0.4 m apart: both touch
    assert sorted(ev.collided) == [0, 1]  # robot 1 stood still but is not done: it was hit
    assert w.state.collided.all() and list(w.state.done_step) == [2, 2]


def test_done_robots_stop_and_stay_visible():
    w = make_world([[0.0, 0.0], [0.6, 0.0], [-2.0, 0.0]], goals=[[-5.0, 0.0], [5.0, 5.0], [-2.0, -0.2]])
    w.step([[1.0, 0.0], [-1.0, 0.0], [0.0, 0.0]])  # 0 and 1 collide, 2 arrives (0.2 m from target)
    st = w.state
    assert st.collided[:2].all() and st.arrived[2]
    assert st.done.all() and w.all_done
    pose = st.pose().copy()
    w.step([[1.0, 1.0]] * 3)
    np.testing.assert_array_equal(w.state.pose(), pose)
    assert np.all(w.state.v == 0) and np.all(w.state.w == 0)
    assert list(w.state.done_step) == [1, 1, 1]
    scans = w.scans()
    assert scans[2, 0] == pytest.approx(2.1 - 0.225, abs=1e-9)  # robot 2 still sees robot 0 ahead


def test_mark_lost_stops_a_robot():
    w = make_world([[0.0, 0.0], [2.0, 2.0]])
    w.step([[0.5, 0.0], [0.5, 0.0]])
    w.mark_lost(1)
    before = w.state.pose()[1].copy()
    w.step([[0.5, 0.0], [0.5, 0.0]])
    np.testing.assert_array_equal(w.state.pose()[1], before)
    assert w.state.lost[1] and w.state.done_step[1] == 1 and not w.state.lost[0]


def test_reset_restores_the_start():
    w = make_world([[0.0, 0.0]], yaws=np.array([0.3]))
    w.step([[1.0, 0.5]])
    w.reset()
    np.testing.assert_array_equal(w.state.pose(), [[0.0, 0.0, 0.3]])
    assert w.state.step == 0 and w.state.path_length_m[0] == 0.0
