"""The numba laser against hand-computed ranges and against the brute-force reference."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hnrn_core import geometry, lidar
from hnrn_core.config import LidarConfig

ARENA = 6.0
LID = LidarConfig()


def cast(px, py, yaw, radius, circles=(), boxes=(), n_beams=LID.n_beams, arena=ARENA, mask=None):
    px, py, yaw, radius = (np.asarray(a, dtype=np.float64).reshape(-1) for a in (px, py, yaw, radius))
    circles = np.asarray(circles, dtype=np.float64).reshape(-1, 3)
    segments = np.concatenate([geometry.arena_segments(arena), geometry.box_segments(np.asarray(boxes, float).reshape(-1, 5))])
    out = np.full((px.shape[0], n_beams), -1.0)
    m = np.ones(px.shape[0], bool) if mask is None else np.asarray(mask, bool)
    lidar.cast_scans(px, py, yaw, radius, m, np.ascontiguousarray(circles), np.ascontiguousarray(segments),
                     n_beams, LID.range_min_m, LID.range_max_m, out)
    ref = lidar.brute_force_scans(px, py, yaw, radius, circles, segments, n_beams, LID.range_min_m, LID.range_max_m)
    return out, ref


# ---- exact values ----------------------------------------------------------------------

def test_open_space_reads_max_range():
    out, ref = cast([0.0], [0.0], [0.3], [0.225])
    assert np.all(out == LID.range_max_m)
    np.testing.assert_array_equal(out, ref)


def test_walls_at_known_distances():
    out, _ = cast([5.0], [5.0], [0.0], [0.225])
    assert out[0, 0] == pytest.approx(1.0, abs=1e-12)  # +x wall
    assert out[0, 90] == pytest.approx(1.0, abs=1e-12)  # +y wall
    assert out[0, 45] == pytest.approx(math.sqrt(2.0), abs=1e-12)  # the corner
    assert out[0, 180] == LID.range_max_m  # -x wall is 11 m away


def test_beam_zero_follows_yaw_and_beams_turn_counter_clockwise():
    out, _ = cast([5.0], [0.0], [math.pi / 2], [0.225])  # facing +y; +x wall is to the right
    assert out[0, 270] == pytest.approx(1.0, abs=1e-12)
    assert out[0, 90] == LID.range_max_m


def test_circle_obstacle_and_other_robot_distances():
    out, ref = cast([0.0, 2.0], [0.0, 0.0], [0.0, 0.0], [0.225, 0.3], circles=[[0.0, -1.5, 0.5]])
    assert out[0, 0] == pytest.approx(2.0 - 0.3, abs=1e-12)  # robot 1 ahead
    assert out[0, 270] == pytest.approx(1.0, abs=1e-12)  # cylinder below
    assert out[1, 180] == pytest.approx(2.0 - 0.225, abs=1e-12)  # robot 0 behind robot 1
    np.testing.assert_allclose(out, ref, atol=1e-9)


def test_rotated_box_face_and_corner():
    # a square of half side 0.5 turned 45 degrees, centred 2 m ahead: its near corner is at 2 - 0.5 sqrt 2
    out, ref = cast([0.0], [0.0], [0.0], [0.2], boxes=[[2.0, 0.0, 0.5, 0.5, math.pi / 4]])
    assert out[0, 0] == pytest.approx(2.0 - 0.5 * math.sqrt(2.0), abs=1e-12)
    np.testing.assert_allclose(out, ref, atol=1e-9)


def test_own_body_is_invisible_and_near_hits_read_range_min():
    out, _ = cast([0.0], [0.0], [0.0], [0.225], circles=[[0.3, 0.0, 0.25]])  # 0.05 m ahead
    assert out[0, 0] == LID.range_min_m
    out, _ = cast([0.0], [0.0], [0.0], [0.225])
    assert np.all(out == LID.range_max_m)


def test_mask_leaves_other_rows_untouched():
    out, _ = cast([0.0, 1.0], [0.0, 0.0], [0.0, 0.0], [0.2, 0.2], mask=[False, True])
    assert np.all(out[0] == -1.0)
    assert out[1, 180] == pytest.approx(0.8, abs=1e-12)


# ---- property tests: numba == brute force to 1e-6 m ------------------------------------

coord = st.one_of(
    st.floats(-ARENA + 0.05, ARENA - 0.05),
    st.floats(ARENA - 0.4, ARENA - 0.05),  # near walls
    st.floats(-ARENA + 0.05, -ARENA + 0.4),
)
angle = st.floats(-math.pi, math.pi)


@st.composite
def configurations(draw):
    n = draw(st.integers(1, 7))
    robots = [(draw(coord), draw(coord), draw(angle), draw(st.floats(0.08, 0.3))) for _ in range(n)]
    circles = [(draw(coord), draw(coord), draw(st.floats(0.05, 1.0))) for _ in range(draw(st.integers(0, 3)))]
    boxes = [(draw(coord), draw(coord), draw(st.floats(0.05, 1.5)), draw(st.floats(0.05, 1.5)), draw(angle))
             for _ in range(draw(st.integers(0, 3)))]
    n_beams = draw(st.sampled_from([360, 360, 90, 37]))
    return np.array(robots).T, circles, boxes, n_beams


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(configurations())
def test_numba_laser_equals_brute_force(cfg):
    (px, py, yaw, radius), circles, boxes, n_beams = cfg
    out, ref = cast(px, py, yaw, radius, circles, boxes, n_beams=n_beams)
    np.testing.assert_allclose(out, ref, rtol=0, atol=1e-6)


def beam_direction(yaw, k, n_beams=LID.n_beams):
    a = yaw + 2.0 * math.pi * k / n_beams
    return np.array([math.cos(a), math.sin(a)])


@settings(max_examples=80, deadline=None)
@given(ox=st.floats(-2, 2), oy=st.floats(-2, 2), yaw=angle, k=st.integers(0, 359), d=st.floats(0.3, 3.4),
       r=st.floats(0.05, 0.8), side=st.sampled_from([-1.0, 1.0]), robot=st.booleans())
def test_tangent_beams(ox, oy, yaw, k, d, r, side, robot):
    """A circle touching beam k from either side (as another robot or as an obstacle)."""
    u = beam_direction(yaw, k)
    n = np.array([-u[1], u[0]]) * side
    c = np.array([ox, oy]) + d * u + r * n
    if robot:
        out, ref = cast([ox, c[0]], [oy, c[1]], [yaw, 0.0], [0.1, r])
    else:
        out, ref = cast([ox], [oy], [yaw], [0.1], circles=[[c[0], c[1], r]])
    np.testing.assert_allclose(out, ref, rtol=0, atol=1e-6)


@settings(max_examples=80, deadline=None)
@given(ox=st.floats(-2, 2), oy=st.floats(-2, 2), yaw=angle, k=st.integers(0, 359), d=st.floats(0.3, 3.4),
       hw=st.floats(0.05, 1.0), hh=st.floats(0.05, 1.0), ang=angle, corner=st.integers(0, 3))
def test_beams_through_box_corners(ox, oy, yaw, k, d, hw, hh, ang, corner):
    """A rotated box with one corner placed on beam k: the grazing edge case of segments."""
    p = np.array([ox, oy]) + d * beam_direction(yaw, k)
    corners = geometry.box_corners(np.array([[0.0, 0.0, hw, hh, ang]]))[0]
    centre = p - corners[corner]
    out, ref = cast([ox], [oy], [yaw], [0.1], boxes=[[centre[0], centre[1], hw, hh, ang]])
    np.testing.assert_allclose(out, ref, rtol=0, atol=1e-6)


@settings(max_examples=60, deadline=None)
@given(configurations())
def test_scan_is_within_range_limits(cfg):
    (px, py, yaw, radius), circles, boxes, n_beams = cfg
    out, _ = cast(px, py, yaw, radius, circles, boxes, n_beams=n_beams)
    assert np.all(out >= LID.range_min_m) and np.all(out <= LID.range_max_m)


def test_centre_on_a_box_edge_sees_it_in_every_direction():
    """Regression: a centre exactly on a segment used to get only half the beam window."""
    out, ref = cast([0.0], [0.0], [0.0], [0.25], boxes=[[0.0, 1.0, 1.0, 1.0, 0.0]])
    np.testing.assert_allclose(out, ref, rtol=0, atol=1e-6)
    assert out[0, 270] == LID.range_min_m  # pointing away from the box, still on its edge


def test_centre_on_a_box_corner_sees_it_in_every_direction():
    """Regression (found by hypothesis): a centre exactly at a segment's end point."""
    out, ref = cast([0.0], [0.0], [0.0], [0.1], boxes=[[1.0, -1.0, 1.0, 1.0, 0.0]])
    np.testing.assert_allclose(out, ref, rtol=0, atol=1e-6)
    assert out[0, 45] == LID.range_min_m
