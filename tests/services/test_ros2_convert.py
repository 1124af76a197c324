"""Real drivers' scans and the robot's limits, translated for the policy (services/ros2_convert.py;
numpy only, no ROS needed)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services import ros2_convert as rc
from tests.ros2.standin_tb3 import Room


def test_no_return_conventions_lds01_and_rep117():
    raw = [0.0, math.inf, math.nan, -math.inf, 0.05, 1.0, 3.6, 0.12, 3.5]
    out = rc.clean_ranges(raw, range_min_m=0.12, range_max_m=3.5)
    #        LDS-01 0  +inf  NaN  -inf (close) below min  a hit  past max  at min  at max
    assert out.tolist() == [3.5, 3.5, 3.5, 0.12, 0.12, 1.0, 3.5, 0.12, 3.5]


@pytest.mark.parametrize("special", [None, 0.0, math.inf, math.nan, -math.inf, 0.05, 3.6, -1.0])
def test_a_scan_is_cleaned_beam_by_beam_whatever_else_it_holds(special):
    """All returns in range (the scan a driver sends most) or one special beam among them: each
    beam comes out as it would alone."""
    rng = np.random.default_rng(3)
    raw = rng.uniform(0.12, 3.5, 360)
    if special is not None:
        raw[17] = special
    out = rc.clean_ranges(raw, range_min_m=0.12, range_max_m=3.5)
    alone = [rc.clean_ranges([b], range_min_m=0.12, range_max_m=3.5)[0] for b in raw]
    assert out.dtype == np.float64 and out.tolist() == alone


def test_a_driver_with_a_longer_range_is_cut_to_the_policys():
    out = rc.clean_ranges([5.0, 11.9, 0.3], range_min_m=0.05, range_max_m=12.0)
    assert out.tolist() == [3.5, 3.5, 0.3]


def _scan(n, angle_min, inc, x=0.3, y=-0.2, yaw=0.4, room=Room()):
    """What a scanner with this layout sees in the stand-in's room (no return beyond 3.5 m)."""
    angles = angle_min + inc * np.arange(n)
    full = room.ranges(x, y, yaw, 3600)
    idx = np.mod(np.rint(angles / (2 * math.pi / 3600)).astype(int), 3600)
    return np.minimum(full[idx], 3.5)


def test_the_lds01_layout_passes_through():
    r = _scan(360, 0.0, 2 * math.pi / 360)
    assert np.array_equal(rc.resample(r, 0.0, 2 * math.pi / 360), r)


@pytest.mark.parametrize("n, angle_min, inc", [
    (720, -math.pi, 2 * math.pi / 720),        # centred on the front, denser
    (360, 0.0, -2 * math.pi / 360),            # clockwise
    (1147, -math.pi, 2 * math.pi / 1147),      # an odd beam count
    (180, math.pi / 4, 2 * math.pi / 180),     # sparser, starting elsewhere
])
def test_any_full_circle_layout_lands_on_the_policys_beams(n, angle_min, inc):
    truth = _scan(360, 0.0, 2 * math.pi / 360)
    out = rc.resample(_scan(n, angle_min, inc), angle_min, inc)
    assert out.shape == (360,)
    # each policy beam reads what its direction sees (a neighbour's reading at most: ~1-2 degrees)
    near = np.minimum.reduce([np.abs(out - np.roll(truth, k)) for k in (-2, -1, 0, 1, 2)])
    assert np.median(np.abs(out - truth)) < 0.02 and np.quantile(near, 0.95) < 0.05


def test_a_denser_scanner_keeps_the_nearest_return_of_each_beam():
    r = np.full(1440, 3.5)
    r[5] = 0.4  # one thin return between policy beams 1 and 2 (1.25 degrees)
    out = rc.resample(r, 0.0, 2 * math.pi / 1440)
    assert out[1] == 0.4 and out.min() == 0.4


def test_a_partial_field_of_view_reads_no_return_outside_it():
    inc = math.radians(0.5)
    n = 541  # 270 degrees centred on the front (-135..135)
    r = np.full(n, 1.0)
    out = rc.resample(r, -math.radians(135), inc)
    assert out[0] == 1.0 and out[134] == 1.0 and out[226] == 1.0  # front, left 134, right 134
    assert np.all(out[137:224] == 3.5)  # behind: not seen


def test_reprojection_gives_the_scan_from_where_the_robot_is_now():
    """The LDS-01's 5 Hz against a 10 Hz policy: a scan 0.2 s old, moved to the pose odometry gives
    now, is closer to what the laser would see from there than the old scan is."""
    room, inc = Room(), 2 * math.pi / 360
    a = (0.0, 0.3, 0.2)
    for v, w in ((0.22, 0.0), (0.22, 1.2), (0.0, 2.84)):  # straight, an arc, a turn in place at full rate
        b = rc.propagate(a, v, w, 0.2)
        old = _scan(360, 0.0, inc, *a, room=room)
        now = _scan(360, 0.0, inc, *b, room=room)
        moved = rc.reproject(old, rc.relative_pose(a, b))
        err_old, err_moved = np.abs(old - now), np.abs(moved - now)
        assert np.median(err_moved) < 0.25 * np.median(err_old) + 1e-3, (v, w)
        assert np.quantile(err_moved, 0.9) < 0.05, (v, w)


def test_reprojection_without_motion_is_the_scan():
    r = _scan(360, 0.0, 2 * math.pi / 360)
    assert np.array_equal(rc.reproject(r, (0.0, 0.0, 0.0)), r)


def test_propagate_follows_the_arc():
    x, y, yaw = rc.propagate((0.0, 0.0, 0.0), 1.0, math.pi / 2, 1.0)  # a quarter circle of radius 2/pi
    r = 2 / math.pi
    assert (x, y, yaw) == pytest.approx((r, r, math.pi / 2))


@pytest.mark.parametrize("cmd, expected", [
    ((1.0, 0.5), (0.22, 0.11)),      # forward speed limits: the curvature (v/w) is kept
    ((0.1, 1.0), (0.1, 1.0)),        # within both limits: unchanged
    ((0.0, -5.68), (0.0, -2.84)),    # turn rate limits
    ((-1.0, 0.0), (-0.22, 0.0)),
    ((math.nan, 0.3), (0.0, 0.0)),   # garbage is a stop
])
def test_commands_are_scaled_as_one_to_the_burgers_limits(cmd, expected):
    assert rc.scale_command(*cmd, rc.BURGER_V_MAX_MPS, rc.BURGER_W_MAX_RPS) == pytest.approx(expected)


def test_this_module_imports_no_ros():
    import subprocess
    import sys

    code = "import sys, services.ros2_convert, services.ros2_msgs; print(sorted(m for m in sys.modules if m.startswith('rclpy')))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    assert out.stdout.strip() == "[]"
