"""Plane geometry: angle wrapping, box corners and edges, point-to-box distance."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hnrn_core import geometry


@pytest.mark.parametrize("angle, wrapped", [
    (0.0, 0.0), (0.5, 0.5), (-0.5, -0.5), (math.pi, -math.pi), (-math.pi, -math.pi),
    (3 * math.pi, -math.pi), (2 * math.pi + 0.25, 0.25), (-2 * math.pi - 0.25, -0.25), (7.0, 7.0 - 2 * math.pi),
])
def test_wrap_angle_values(angle, wrapped):
    assert geometry.wrap_angle(angle) == pytest.approx(wrapped, abs=1e-12)


@given(st.floats(-1e4, 1e4))
def test_wrap_angle_range_and_equivalence(a):
    w = float(geometry.wrap_angle(a))
    assert -math.pi <= w < math.pi
    turns = (a - w) / (2 * math.pi)
    assert turns == pytest.approx(round(turns), abs=1e-9)


def test_wrap_angle_arrays_keep_shape():
    a = np.array([[0.0, 4.0], [-4.0, 10.0]])
    np.testing.assert_allclose(geometry.wrap_angle(a), [[0.0, 4.0 - 2 * math.pi], [-4.0 + 2 * math.pi, 10.0 - 4 * math.pi]])


def test_box_corners_axis_aligned_and_rotated():
    c = geometry.box_corners(np.array([[1.0, 2.0, 0.5, 0.25, 0.0]]))[0]
    np.testing.assert_allclose(c, [[1.5, 2.25], [0.5, 2.25], [0.5, 1.75], [1.5, 1.75]])
    c = geometry.box_corners(np.array([[0.0, 0.0, 2.0, 1.0, math.pi / 2]]))[0]  # long side now along y
    np.testing.assert_allclose(c, [[-1.0, 2.0], [-1.0, -2.0], [1.0, -2.0], [1.0, 2.0]], atol=1e-12)


@given(st.floats(-5, 5), st.floats(-5, 5), st.floats(0.01, 3), st.floats(0.01, 3), st.floats(-4, 4))
def test_box_corners_counter_clockwise_with_right_area(cx, cy, hw, hh, ang):
    c = geometry.box_corners(np.array([[cx, cy, hw, hh, ang]]))[0]
    x, y = c[:, 0], c[:, 1]
    area = 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
    assert area == pytest.approx(4 * hw * hh, rel=1e-9)
    np.testing.assert_allclose(c.mean(axis=0), [cx, cy], atol=1e-9)


def test_box_segments_close_the_outline():
    seg = geometry.box_segments(np.array([[0.0, 0.0, 1.0, 1.0, 0.3], [2.0, 2.0, 0.5, 0.2, 0.0]]))
    assert seg.shape == (8, 4)
    for k in range(2):
        s = seg[4 * k:4 * k + 4]
        np.testing.assert_allclose(s[:, 2:], np.roll(s[:, :2], -1, axis=0))


def test_arena_segments_are_the_four_walls():
    seg = geometry.arena_segments(6.0)
    assert seg.shape == (4, 4)
    assert {tuple(map(float, s[:2])) for s in seg} == {(6.0, 6.0), (-6.0, 6.0), (-6.0, -6.0), (6.0, -6.0)}


def test_point_box_distance_exact_values():
    box = np.array([[0.0, 0.0, 1.0, 0.5, 0.0]])
    px = np.array([0.0, 3.0, 0.0, 4.0, 0.5])
    py = np.array([0.0, 0.0, 2.0, 4.5, 0.4])
    np.testing.assert_allclose(geometry.point_box_distance(px, py, box)[:, 0], [0.0, 2.0, 1.5, 5.0, 0.0])
    rot = np.array([[0.0, 0.0, 1.0, 1.0, math.pi / 4]])  # a diamond: corner at (sqrt 2, 0)
    assert geometry.point_box_distance(np.array([2.0]), np.array([0.0]), rot)[0, 0] == pytest.approx(2.0 - math.sqrt(2.0))


def _segment_distance(p, seg):
    a, b = seg[:2], seg[2:]
    u = np.clip(np.dot(p - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0)
    return float(np.hypot(*(a + u * (b - a) - p)))


@settings(max_examples=200)
@given(st.floats(-4, 4), st.floats(-4, 4), st.floats(-2, 2), st.floats(-2, 2),
       st.floats(0.05, 2), st.floats(0.05, 2), st.floats(-4, 4))
def test_point_box_distance_matches_edges(px, py, cx, cy, hw, hh, ang):
    box = np.array([[cx, cy, hw, hh, ang]])
    d = geometry.point_box_distance(np.array([px]), np.array([py]), box)[0, 0]
    c, s = math.cos(ang), math.sin(ang)
    lx, ly = c * (px - cx) + s * (py - cy), -s * (px - cx) + c * (py - cy)
    if abs(lx) <= hw and abs(ly) <= hh:
        assert d == 0.0
    else:
        edge = min(_segment_distance(np.array([px, py]), s4) for s4 in geometry.box_segments(box))
        assert d == pytest.approx(edge, abs=1e-9)
