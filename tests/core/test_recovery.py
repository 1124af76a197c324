"""Stall recovery: exact timing and geometry of the detour, per-robot independence, and the
wall stall it exists for (a roll-out with the shipped weights)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hnrn_core.policies.base import Observation
from hnrn_core.policies.recovery import RecoveryConfig, StallRecovery, sector_clearance
from hnrn_core.policies.registry import make_policy
from hnrn_core.rollout import run_episode
from hnrn_core.scenarios import make_scenario
from hnrn_core.world import World, WorldConfig

OPEN = 3.5
WINDOW = round(RecoveryConfig().window_s / RecoveryConfig().dt_s)  # 80 steps
DETOUR = round(RecoveryConfig().detour_s / RecoveryConfig().dt_s)  # 30 steps
STILL = round(RecoveryConfig().still_s / RecoveryConfig().dt_s)  # 30 steps
WINDOW_ONLY = RecoveryConfig(turn_first_deg=None, still_s=None)


def obs_of(pose, goal, scan=None, active=None) -> Observation:
    pose = np.asarray(pose, float).reshape(-1, 3)
    n = len(pose)
    return Observation(scan=np.full((n, 360), OPEN) if scan is None else np.asarray(scan, float),
                       pose=pose, velocity=np.zeros((n, 2)), goal=np.asarray(goal, float).reshape(-1, 2),
                       radius=np.full(n, 0.225), active=np.ones(n, bool) if active is None else np.asarray(active))


def test_sector_clearance_reads_the_sector_around_a_bearing():
    scan = np.full(360, OPEN)
    scan[90] = 0.8  # 90 degrees to the left
    scan[300] = 1.2  # 60 degrees to the right
    assert sector_clearance(scan, np.pi / 2, np.pi / 6) == 0.8
    assert sector_clearance(scan, -np.pi / 2, np.pi / 6) == 1.2  # beam 300 is within 30 degrees of 270
    assert sector_clearance(scan, -np.pi / 2 - 2 * np.pi, np.pi / 6) == 1.2  # bearings wrap
    assert sector_clearance(scan, 0.0, np.pi / 6) == OPEN


def test_a_robot_standing_still_detours_after_the_window_to_the_open_side():
    rec = StallRecovery(WINDOW_ONLY)  # the turn in place and the standstill trigger: next tests
    rec.reset(1)
    scan = np.full((1, 360), OPEN)
    scan[0, 80:100] = 0.6  # something on its left
    o = obs_of([0.0, 0.0, 0.0], [3.0, 0.0], scan)  # target straight ahead (+x)
    for _ in range(WINDOW):  # call 1 sets the best distance; calls 2..80 count 79 steps without progress
        np.testing.assert_array_equal(rec.targets(o), [[3.0, 0.0]])
    sub = rec.targets(o)  # the 80th step without progress
    np.testing.assert_allclose(sub, [[0.0, -1.5]], atol=1e-12)  # perpendicular, on the right (open) side
    assert rec.detours.tolist() == [1]
    for _ in range(DETOUR - 1):
        np.testing.assert_allclose(rec.targets(o), sub)
    np.testing.assert_array_equal(rec.targets(o), [[3.0, 0.0]])  # detour over after detour_s


@pytest.mark.parametrize("n", [1, 2])
def test_a_detour_starts_with_a_turn_in_place_that_does_not_use_up_the_detour(n):
    """The sub-goal is 90 degrees right of the heading: the robot turns right in place (v = 0,
    full rate) until it faces the sub-goal within 20 degrees; the 3 s of the detour start then."""
    rec = StallRecovery(RecoveryConfig(still_s=None))
    rec.reset(n)
    scan = np.full((n, 360), OPEN)
    scan[:, 80:100] = 0.6  # something on its left: the detour goes right, to (0, -1.5)
    pose = np.zeros((n, 3))
    goal = np.tile([3.0, 0.0], (n, 1))
    action = np.full((n, 2), 0.5)
    for _ in range(WINDOW):
        rec.targets(obs_of(pose, goal, scan))
        assert rec.turning.tolist() == [0.0] * n
        np.testing.assert_array_equal(rec.turn_in_place(action), action)
    turns = 0
    while True:
        sub = rec.targets(obs_of(pose, goal, scan))
        if rec.turning[0] == 0.0:
            break
        np.testing.assert_allclose(sub[0], [0.0, -1.5], atol=1e-12)
        assert rec.turning.tolist() == [-1.0] * n and rec.detour_steps_left.tolist() == [DETOUR] * n
        np.testing.assert_array_equal(rec.turn_in_place(action), np.tile([0.0, -1.0], (n, 1)))
        pose[:, 2] -= 0.1  # 1 rad/s for 0.1 s
        turns += 1
    # 90 degrees - 20 at 5.7 degrees a step: 13 steps of turning, then the detour counts down
    assert turns == 13 and abs(np.degrees(pose[0, 2]) + 90) <= 20
    assert rec.detour_steps_left.tolist() == [DETOUR - 1] * n
    np.testing.assert_array_equal(rec.turn_in_place(action), action)


@pytest.mark.parametrize("n", [1, 3])
def test_standing_still_is_a_stall_before_the_window_but_moving_without_progress_is_not(n):
    """Robot 0 stands still (jitter under 0.1 m): stalled after 3 s. Robot 1 circles its start
    at 0.5 m radius, never getting closer to its target: it waits out the 8 s window."""
    rec = StallRecovery(RecoveryConfig(turn_first_deg=None))
    rec.reset(n)
    goal = np.tile([3.0, 0.0], (n, 1))
    started = {}
    for k in range(WINDOW + 5):
        pose = np.zeros((n, 3))
        pose[0, :2] = 0.04 * np.cos(k), 0.04 * np.sin(k)
        if n > 1:
            pose[1:, :2] = -1.0 + 0.5 * np.cos(0.3 * k), 0.5 * np.sin(0.3 * k)
        rec.targets(obs_of(pose, goal))
        for i in np.flatnonzero(rec.detours):
            started.setdefault(int(i), k)
    # call 1 anchors the robot, calls 2..31 count 30 steps standing still (as the window counts)
    assert started[0] == STILL
    if n > 1:
        assert started[1] == WINDOW and started[2] == WINDOW


def test_the_detour_ends_when_the_subgoal_is_reached_and_progress_restarts():
    rec = StallRecovery(WINDOW_ONLY)
    rec.reset(1)
    o = obs_of([0.0, 0.0, 0.0], [3.0, 0.0])
    for _ in range(WINDOW + 1):
        sub = rec.targets(o)
    assert rec.detouring.all()
    at_sub = obs_of([sub[0, 0], sub[0, 1] - 0.1, 0.0], [3.0, 0.0])
    np.testing.assert_array_equal(rec.targets(at_sub), [[3.0, 0.0]])
    assert not rec.detouring.any()
    # the best distance was forgotten at the detour: the robot gets a full window again
    for _ in range(WINDOW - 1):
        rec.targets(at_sub)
    assert rec.detours.tolist() == [1]


def test_progress_and_inactivity_prevent_detours():
    rec = StallRecovery()
    rec.reset(2)
    for k in range(3 * WINDOW):
        x = 0.01 * k  # robot 0 closes in 1 m per 100 steps: 0.5 m progress every 50 steps
        o = obs_of([[x, 0.0, 0.0], [0.0, 5.0, 0.0]], [[20.0, 0.0], [3.0, 5.0]], active=[True, False])
        np.testing.assert_array_equal(rec.targets(o), o.goal)
    assert rec.detours.tolist() == [0, 0]


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(-5, 5), st.floats(-5, 5), st.floats(-3, 3)), min_size=2, max_size=4),
       st.integers(0, 2**31 - 1), st.booleans())
def test_a_batch_decides_as_its_robots_alone(poses, seed, gap):
    """The distributed invariant: an agent process (N = 1) sees what its row of the batch sees."""
    rng = np.random.default_rng(seed)
    n = len(poses)
    goals = rng.uniform(-5, 5, (n, 2))
    config = RecoveryConfig(gap_step_deg=5.0 if gap else None)
    batch, alone = StallRecovery(config), [StallRecovery(config) for _ in range(n)]
    batch.reset(n)
    for r in alone:
        r.reset(1)
    pose = np.array(poses, float)
    for _ in range(WINDOW + 40):
        pose[:, :2] += rng.normal(0, 0.004, (n, 2))  # jitter, no progress: everybody stalls
        scans = rng.uniform(0.3, OPEN, (n, 360))
        scans[:, rng.integers(0, 360):][:, :60] = OPEN  # an opening somewhere, so gaps are found too
        out = batch.targets(obs_of(pose, goals, scans))
        for i, r in enumerate(alone):
            np.testing.assert_array_equal(out[i], r.targets(obs_of(pose[i], goals[i], scans[i:i + 1]))[0])
    assert batch.detours.sum() >= n


@pytest.mark.parametrize("recovery", [False, True])
def test_the_head_on_standoff_is_what_recovery_breaks(recovery):
    """circle-2 seed 0 with the corridor avoidance (hnrn-scripted): the two robots meet head-on,
    each brakes for the other, and the memoryless eq 9 holds both still (target forward, avoidance
    back, cancelling) for the whole minute. With the recovery each detours once and both arrive."""
    policy = make_policy("hnrn-scripted", avoidance="corridor", recovery=recovery)
    res = run_episode(World(make_scenario("circle-2", 0), WorldConfig()), policy, seed=0)
    st = res.world.state
    assert not st.collided.any()
    if recovery:
        assert st.arrived.all() and policy.recovery.detours.tolist() == [1, 1]
    else:
        assert not st.arrived.any() and res.metrics.steps == 600


def test_recovery_modes_select_each_rule():
    from hnrn_core.errors import UserError

    full, quick, side, window = (make_policy("hnrn", recovery_mode=m).recovery.config
                                 for m in ("full", "quick", "side", "window"))
    assert make_policy("hnrn").recovery.config == full
    assert make_policy("hnrn-plus").recovery.config == quick == make_policy("hnrn-scripted").recovery.config
    assert (full.still_s, full.turn_first_deg, full.gap_step_deg) == (4.5, 20.0, 5.0)
    assert (quick.still_s, quick.turn_first_deg, quick.gap_step_deg) == (3.0, 20.0, 5.0)
    assert (side.still_s, side.turn_first_deg, side.gap_step_deg) == (3.0, 20.0, None)
    assert (window.still_s, window.turn_first_deg, window.gap_step_deg) == (None, None, None)
    assert window.window_s == side.window_s == full.window_s
    with pytest.raises(UserError, match="unknown recovery mode 'fast'"):
        make_policy("hnrn", recovery_mode="fast")


GAP = RecoveryConfig(turn_first_deg=None, still_s=None, gap_step_deg=5.0)


def ring(*gaps, at_m=1.0):
    """A scan of robots all around at `at_m`, open over the given (from, to) bearing ranges
    (degrees, inclusive). A corridor 0.225 + 0.1 m a side clears the ring's returns along a
    heading iff every beam within asin(0.325) = 19 degrees of it is open."""
    scan = np.full((1, 360), at_m)
    for lo, hi in gaps:
        scan[0, [d % 360 for d in range(lo, hi + 1)]] = OPEN
    return scan


def stalled_subgoal(config, scan, goal=(3.0, 0.0)):
    rec = StallRecovery(config)
    rec.reset(1)
    o = obs_of([0.0, 0.0, 0.0], list(goal), scan)
    for _ in range(WINDOW):
        rec.targets(o)
    return rec.targets(o)[0]


def bearing_deg(sub):
    assert np.hypot(*sub) == pytest.approx(1.5)
    return float(np.degrees(np.arctan2(sub[1], sub[0])))


def test_a_gap_seeking_detour_heads_through_the_free_corridor_nearest_the_target():
    # open from -50 to -10 degrees: only headings -32..-28 clear it; in 5-degree steps, -30
    assert bearing_deg(stalled_subgoal(GAP, ring((-50, -10)))) == pytest.approx(-30.0)
    assert bearing_deg(stalled_subgoal(GAP, ring((10, 50)))) == pytest.approx(30.0)
    # a wide opening straight ahead: the target bearing itself
    assert bearing_deg(stalled_subgoal(GAP, ring((-60, 60)))) == pytest.approx(0.0)


def test_a_gap_too_narrow_for_the_robot_is_not_taken_and_no_gap_falls_back_to_the_side_rule():
    for scan in (ring((-40, -10)), ring()):  # 31 degrees open: the corridor needs 37
        np.testing.assert_allclose(stalled_subgoal(GAP, scan), stalled_subgoal(WINDOW_ONLY, scan))
    np.testing.assert_allclose(stalled_subgoal(GAP, ring()), [0.0, 1.5], atol=1e-12)  # both sides shut: left


def test_equal_gaps_on_both_sides_keep_right():
    assert bearing_deg(stalled_subgoal(GAP, ring((-50, -10), (10, 50)))) == pytest.approx(-30.0)
