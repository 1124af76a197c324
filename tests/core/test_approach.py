"""The clear approach: exact cases of the swept corridor, a property against a per-beam check,
and what it does to lambda_s."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from hnrn_core.policies.approach import ClearApproach

BEAMS = 360
RMAX = 3.5
RADIUS = 0.225


def scan_with(*returns):
    """A 360-beam scan seeing nothing but the given (beam, range) returns."""
    s = np.full((1, BEAMS), RMAX)
    for beam, r in returns:
        s[0, beam % BEAMS] = r
    return s


def heading(deg):
    a = math.radians(deg)
    return np.array([[math.cos(a), math.sin(a)]])


def is_clear(scan, deg=0.0, dist=2.0, radius=RADIUS, approach=ClearApproach()):
    return bool(approach.clear(scan, heading(deg), np.array([dist]), np.array([radius]), RMAX)[0])


def test_an_empty_scan_is_clear_within_range_only():
    assert is_clear(scan_with(), dist=2.0)
    assert is_clear(scan_with(), dist=2.99)
    assert not is_clear(scan_with(), dist=3.0)  # within_m is exclusive
    assert not is_clear(scan_with(), dist=5.0)


def test_a_return_on_the_way_blocks_it():
    assert not is_clear(scan_with((0, 1.0)))
    # the target 90 degrees left, a return there at 1 m
    assert not is_clear(scan_with((90, 1.0)), deg=90.0)
    assert is_clear(scan_with((0, 1.0)), deg=90.0)


def test_the_corridor_is_the_robot_wide_plus_the_margin():
    # a return at beam b, range r lies sin(b) * r off a straight-ahead way
    # a return on beam 20 at range r lies r sin(20 deg) off a straight-ahead way
    for off, clear in ((RADIUS + 0.1 - 0.01, False), (RADIUS + 0.1 + 0.01, True)):
        r = off / math.sin(math.radians(20))
        assert is_clear(scan_with((20, r))) is clear, (r, off)
        assert is_clear(scan_with((-20, r))) is clear  # either side


def test_returns_behind_the_robot_or_past_the_point_do_not_count():
    assert is_clear(scan_with((180, 0.3), (170, 0.4)))
    assert is_clear(scan_with((0, 2.0 + RADIUS + 0.05)), dist=2.0)
    assert not is_clear(scan_with((0, 2.0 + RADIUS - 0.05)), dist=2.0)  # the robot's front would touch it


def test_a_wider_robot_needs_a_wider_corridor():
    r = 0.3 / math.sin(math.radians(20))  # a return 0.3 m off the way
    assert is_clear(scan_with((20, r)), radius=0.15)
    assert not is_clear(scan_with((20, r)), radius=0.25)


def test_lambda_s_is_lowered_only_where_clear_and_never_raised():
    approach = ClearApproach(lambda_s=1.0)
    scans = np.vstack([scan_with(), scan_with((0, 1.0)), scan_with(), scan_with()])
    headings = np.vstack([heading(0)] * 4)
    dist = np.array([2.0, 2.0, 3.2, 2.0])
    hazard = np.array([5.0, 5.0, 5.0, 0.5])
    out = approach(hazard, scans, headings, dist, np.full(4, RADIUS), RMAX)
    np.testing.assert_array_equal(out, [1.0, 5.0, 5.0, 0.5])
    far = approach(hazard, scans, headings, np.full(4, 4.0), np.full(4, RADIUS), RMAX)
    assert far is hazard  # nobody near its point: the corridor is not even computed
    open_space = np.ones(4)
    assert approach(open_space, scans, headings, dist, np.full(4, RADIUS), RMAX) is open_space  # nothing to lower


def brute_force(scan_row, deg, dist, radius, margin, within):
    if not dist < within:
        return False
    u = (math.cos(math.radians(deg)), math.sin(math.radians(deg)))
    for k, r in enumerate(scan_row):
        if not r < RMAX:
            continue
        px, py = r * math.cos(2 * math.pi * k / BEAMS), r * math.sin(2 * math.pi * k / BEAMS)
        along = px * u[0] + py * u[1]
        off = py * u[0] - px * u[1]
        if 0.0 < along < dist + radius and abs(off) < radius + margin:
            return False
    return True


@settings(max_examples=200, deadline=None)
@given(returns=st.lists(st.tuples(st.integers(0, BEAMS - 1), st.floats(0.12, 3.49)), max_size=12),
       deg=st.floats(-180.0, 180.0), dist=st.floats(0.0, 3.4), radius=st.floats(0.08, 0.3))
def test_the_corridor_matches_a_per_beam_check(returns, deg, dist, radius):
    scan = scan_with(*returns)
    approach = ClearApproach()
    got = is_clear(scan, deg, dist, radius, approach)
    want = brute_force(scan[0], deg, dist, radius, approach.margin_m, approach.within_m)
    if got != want:  # only a return within rounding of the corridor's edge may disagree
        u = heading(deg)[0]
        k = np.arange(BEAMS) * (2 * np.pi / BEAMS)
        px, py = scan[0] * np.cos(k), scan[0] * np.sin(k)
        edge = np.minimum(np.abs(np.abs(py * u[0] - px * u[1]) - radius - approach.margin_m),
                          np.minimum(np.abs(px * u[0] + py * u[1]), np.abs(px * u[0] + py * u[1] - dist - radius)))
        assert edge[scan[0] < RMAX].min() < 1e-9, (got, want)
