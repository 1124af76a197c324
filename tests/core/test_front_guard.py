"""The speed guard's front limit: geometry (property test), the one-robot path, and what it changes."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from hnrn_core.policies.safety import SpeedGuard

GUARD = SpeedGuard(side=False, front=True)
BEAMS = 360


def _margin(bearing: np.ndarray) -> np.ndarray:
    g = GUARD
    return g.front_margin_beside_m + (g.front_margin_m - g.front_margin_beside_m) * np.cos(bearing)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(0.12, 3.5), min_size=BEAMS, max_size=BEAMS), st.floats(0.08, 0.3))
def test_no_return_ahead_comes_within_radius_plus_margin(ranges, radius):
    scan = np.array([ranges])
    limit = float(GUARD.front_limit(scan, np.array([radius]))[0])
    assert 0.0 <= limit <= 1.0
    s = limit * 0.1  # metres travelled straight in one 0.1 s step at 1 m/s full speed
    deg = np.arange(BEAMS)
    a = np.radians(deg)
    ahead = (deg <= 89) | (deg >= 271)  # the forward half the limit looks at
    px, py = scan[0] * np.cos(a), scan[0] * np.sin(a)
    R = radius + _margin(a)
    if np.any(ahead & (scan[0] < R)):
        assert limit == 0.0  # something ahead is already within the margin: no forward travel
    else:
        after = np.hypot(px - s, py)
        assert np.all(after[ahead] >= R[ahead] - 1e-9)


def test_open_space_is_full_speed_and_a_wall_ahead_stops():
    open_scan = np.full((1, BEAMS), 3.5)
    assert GUARD.front_limit(open_scan, np.array([0.225]))[0] == 1.0
    wall = np.full((1, BEAMS), 3.5)
    wall[0, :5] = wall[0, -5:] = 0.3  # 0.3 m ahead: inside 0.225 + 0.12
    assert GUARD.front_limit(wall, np.array([0.225]))[0] == 0.0
    # a return right beside (90 degrees) never limits forward travel
    side = np.full((1, BEAMS), 3.5)
    side[0, 88:93] = 0.25
    assert GUARD.front_limit(side, np.array([0.225]))[0] == 1.0


def test_front_limit_caps_forward_only_and_never_the_turn():
    scan = np.full((2, BEAMS), 3.5)
    scan[:, :3] = 0.4  # 0.4 m ahead: 0.055 m of travel allowed, 0.55 of full speed
    out = GUARD(np.array([[1.0, 0.7], [-0.5, -1.0]]), scan, np.full(2, 0.225))
    np.testing.assert_allclose(out[0], [GUARD.front_limit(scan[:1], np.array([0.225]))[0], 0.7])
    assert 0.0 < out[0, 0] < 1.0
    np.testing.assert_allclose(out[1], [-0.5, -1.0])  # reversing away is the rear limit's business


def test_one_robot_path_equals_the_batch():
    rng = np.random.default_rng(0)
    scans = rng.uniform(0.12, 3.5, (20, BEAMS))
    scans[:, :20] = rng.uniform(0.2, 0.8, (20, 20))
    actions = rng.uniform(-1, 1, (20, 2))
    radii = rng.uniform(0.1, 0.3, 20)
    batch = GUARD(actions, scans, radii)
    for i in range(20):
        np.testing.assert_array_equal(GUARD(actions[i:i + 1], scans[i:i + 1], radii[i:i + 1]), batch[i:i + 1])


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(0.12, 3.5), min_size=BEAMS, max_size=BEAMS), st.floats(0.08, 0.3),
       st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.integers(0, BEAMS - 1), st.integers(1, 60), st.booleans())
def test_one_robot_path_equals_the_batch_bit_for_bit(ranges, radius, v, w, at, width, open_space):
    """With returns at any bearing and distance (`at`, `width`: a block of near returns, in open
    space or among random returns), limits from none to a stop, as an agent's one-robot path
    computes them and as the batch does for the same row among others."""
    scan = np.full((1, BEAMS), 3.5) if open_space else np.array([ranges])
    idx = (at + np.arange(width)) % BEAMS
    scan[0, idx] = np.minimum(scan[0, idx], 0.12 + 0.5 * np.linspace(0.0, 1.0, width))
    guard = SpeedGuard(front=True)  # rear, side and front limits, as hnrn-plus has them
    for g in (GUARD, guard):
        one = g(np.array([[v, w]]), scan, np.array([radius]))
        batch = g(np.array([[v, w], [0.5, 0.0]]), np.vstack([scan, np.full((1, BEAMS), 3.5)]), np.array([radius, 0.2]))
        assert one.view(np.int64).tolist() == batch[:1].view(np.int64).tolist()
