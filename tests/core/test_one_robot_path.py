"""The one-robot paths of the stall recovery and the speed guard (what an agent process runs,
N = 1) against their batch paths (in-process evaluation): the same outputs bit for bit, and the
same memory, over random scans, poses and targets, through detour starts, early and timed-out
detour ends, inactive robots, and guard limits engaged. Then the whole HNRN policy: a batch
roll-out equals one policy object per robot fed its own row (the lockstep == in-process
invariant without Zenoh): the recovery's memory exactly, the actions to 1e-12 (the actor's BLAS
product rounds a batch of rows and a single row differently in the last bit, which is why
tests/e2e/test_distributed.py allows 1e-9)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hnrn_core.policies.base import Observation
from hnrn_core.policies.hnrn import fuse
from hnrn_core.policies.one_robot import fuse_one, target_velocity_one
from hnrn_core.policies.recovery import RecoveryConfig, StallRecovery
from hnrn_core.policies.registry import make_policy
from hnrn_core.policies.safety import SpeedGuard
from hnrn_core.policies.target import target_velocity
from hnrn_core.rollout import observe
from hnrn_core.scenarios import make_scenario
from hnrn_core.world import World

OPEN = 3.5


def bits(a) -> np.ndarray:
    """The float64 bit patterns: equal means the same number, signed zeros included."""
    return np.ascontiguousarray(np.asarray(a, np.float64)).view(np.int64)


def row(o: Observation, i: int) -> Observation:
    """Robot i's own observation, shaped as an agent builds it (services/agent.py)."""
    return Observation(scan=o.scan[i][None, :].copy(), pose=np.array([o.pose[i]]), velocity=np.array([o.velocity[i]]),
                       goal=np.array([o.goal[i]]), radius=np.array([o.radius[i]]), active=np.array([o.active[i]]),
                       range_max_m=o.range_max_m, robot_ids=np.array([i]))


def memory(rec: StallRecovery, i: int | None = None) -> tuple:
    sel = slice(None) if i is None else slice(i, i + 1)
    return (bits(rec.best_m[sel]).tolist(), rec.steps_without_progress[sel].tolist(),
            rec.detour_steps_left[sel].tolist(), bits(rec.subgoal[sel]).tolist(), rec.detours[sel].tolist(),
            bits(rec.turning[sel]).tolist(), rec.steps_standing_still[sel].tolist())


@settings(max_examples=30, deadline=None)
@given(n=st.integers(2, 5), seed=st.integers(0, 2**31 - 1), window_s=st.sampled_from([0.5, 1.0, 8.0]),
       detour_s=st.sampled_from([0.3, 1.0, 3.0]), speed=st.sampled_from([0.0, 0.04, 0.2]))
def test_recovery_one_robot_path_equals_the_batch(n, seed, window_s, detour_s, speed):
    """Robots jitter in place (no progress: they stall and detour) and, while detouring, drive
    towards the sub-goal at `speed` m/step (0.2: it is reached and the detour ends early; 0:
    the detour runs out). Robots other than robot 0 go inactive and back."""
    rng = np.random.default_rng(seed)
    cfg = RecoveryConfig(window_s=window_s, detour_s=detour_s)
    batch, alone = StallRecovery(cfg), [StallRecovery(cfg) for _ in range(n)]
    batch.reset(n)
    for r in alone:
        r.reset(1)
    pose = np.column_stack([rng.uniform(-5, 5, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
    goal = rng.uniform(-5, 5, (n, 2))
    active = np.ones(n, bool)
    steps = 3 * round(window_s / 0.1) + 2 * round(detour_s / 0.1) + 20
    turned = 0
    for _ in range(steps):
        scan = rng.uniform(0.12, OPEN, (n, 360))
        scan[rng.random((n, 360)) < 0.3] = OPEN
        o = Observation(scan=scan, pose=pose.copy(), velocity=np.zeros((n, 2)), goal=goal.copy(),
                        radius=np.full(n, 0.225), active=active.copy())
        out = batch.targets(o)
        for i, r in enumerate(alone):
            mine = r.targets(row(o, i))
            assert mine.shape == (1, 2)
            assert bits(mine[0]).tolist() == bits(out[i]).tolist()
            assert memory(r) == memory(batch, i)
        action = rng.uniform(-1, 1, (n, 2))
        mine = [r.turn_in_place(action[i:i + 1]) for i, r in enumerate(alone)]
        assert bits(np.concatenate(mine)).tolist() == bits(batch.turn_in_place(action)).tolist()
        turned += int((batch.turning != 0).sum())
        detouring = batch.detouring
        step = out - pose[:, :2]
        norm = np.maximum(np.hypot(step[:, 0], step[:, 1]), 1e-12)
        pose[:, :2] += np.where(detouring[:, None], speed * step / norm[:, None], rng.normal(0, 0.004, (n, 2)))
        pose[:, 2] = rng.uniform(-np.pi, np.pi, n)
        flip = rng.random(n) < 0.02
        flip[0] = False  # robot 0 stays active: it detours in every example
        active[flip] = ~active[flip]
    assert batch.detours.sum() >= 1 and turned >= 1  # random headings: most detours start with a turn


def test_recovery_one_robot_memory_reads_as_arrays_and_resets():
    rec = StallRecovery(RecoveryConfig(window_s=0.2, detour_s=0.3))
    rec.reset(1)
    o = Observation(scan=np.full((1, 360), OPEN), pose=np.zeros((1, 3)), velocity=np.zeros((1, 2)),
                    goal=np.array([[3.0, 0.0]]), radius=np.array([0.225]), active=np.array([True]))
    for _ in range(3):
        rec.targets(o)
    assert rec.detours.tolist() == [1] and rec.detouring.tolist() == [True]
    assert rec.detour_steps_left.tolist() == [3] and rec.best_m.tolist() == [np.inf]
    rec.reset(1)
    assert memory(rec) == (bits([np.inf]).tolist(), [0], [0], bits([[0.0, 0.0]]).tolist(), [0], bits([0.0]).tolist(), [0])
    rec.reset(3)  # back to the batch path
    assert rec.detours.tolist() == [0, 0, 0]


def guard_cases(rng, n: int, radius: float, guard: SpeedGuard) -> tuple[np.ndarray, np.ndarray]:
    """Scans with returns on and around the guard's ramps (free space exactly 0, half, all of
    the ramp) and sector edges, and actions including the limits' own values."""
    scan = np.where(rng.random((n, 360)) < 0.5, OPEN, rng.uniform(0.0, OPEN, (n, 360)))
    for i in range(n):
        k = rng.integers(0, 360, 4)
        free = rng.choice([0.0, 0.5, 1.0, 1.5, -0.3]) * np.array([guard.rear_ramp_m, guard.side_ramp_m])
        scan[i, k[0]] = radius + guard.rear_margin_m + free[0]
        scan[i, k[1]] = radius + guard.side_margin_m + free[1]
        scan[i, k[2:]] = rng.uniform(0.12, 0.6, 2)
    scan = np.clip(scan, 0.0, OPEN)
    action = rng.uniform(-1.0, 1.0, (n, 2))
    pick = rng.random((n, 2))
    action[pick < 0.15] = -1.0
    action[(pick >= 0.15) & (pick < 0.3)] = 1.0
    action[(pick >= 0.3) & (pick < 0.35)] = 0.0
    return scan, action


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(2, 12), side=st.booleans(),
       radius=st.sampled_from([0.1, 0.225, 0.3]))
def test_guard_one_robot_path_equals_the_batch(seed, n, side, radius):
    rng = np.random.default_rng(seed)
    guard = SpeedGuard(side=side)
    scan, action = guard_cases(rng, n, radius, guard)
    radii = np.full(n, radius)
    out = guard(action, scan, radii)
    for i in range(n):
        mine = guard(action[i:i + 1], scan[i:i + 1], radii[i:i + 1])
        assert mine.shape == (1, 2)
        assert bits(mine[0]).tolist() == bits(out[i]).tolist(), (i, action[i], out[i], mine[0])
    assert not np.shares_memory(out, action)


def test_guard_one_robot_path_engages_both_limits_exactly():
    """The one-robot path on the exact cases of tests/core/test_safety.py."""
    g = SpeedGuard()
    scan = np.full((1, 360), OPEN)
    scan[0, 180] = 0.225 + 0.1 + 0.15  # half the rear ramp free
    scan[0, 90] = 0.225 + 0.05  # a quarter of the side ramp free
    np.testing.assert_allclose(g(np.array([[-1.0, 0.7]]), scan, np.array([0.225])), [[-0.5, 0.7]])
    np.testing.assert_allclose(g(np.array([[1.0, 0.3]]), scan, np.array([0.225])), [[0.25, 0.3]])
    np.testing.assert_array_equal(SpeedGuard(side=False)(np.array([[1.0, 0.3]]), scan, np.array([0.225])), [[1.0, 0.3]])
    act = np.array([[-1.0, 0.7]])
    g(act, scan, np.array([0.225]))
    np.testing.assert_array_equal(act, [[-1.0, 0.7]])  # the input is not modified


class Recording:
    """Wraps a policy's speed guard or clear approach and counts the entries of its first
    argument (an action, lambda_s) that it changed."""

    def __init__(self, inner):
        self.inner, self.engaged = inner, 0

    def __getattr__(self, name):  # the wrapped object's settings (the one-robot path reads within_m)
        return getattr(self.inner, name)

    def __call__(self, first, *rest):
        out = self.inner(first, *rest)
        self.engaged += int(np.sum(out != first))
        return out


@pytest.mark.parametrize("method, scenario, seed, steps, detours, guarded", [
    ("hnrn", "random-8", 12, 150, True, True),  # a detour, the front and rear limits engage
    ("hnrn", "random-20", 6, 150, True, True),  # the guard engages, and robots detour
    ("hnrn-plus", "random-8", 3, 150, True, True),  # the side limit too, and a detour
])
def test_policy_batch_equals_one_policy_per_robot(method, scenario, seed, steps, detours, guarded):
    """Shipped weights, in-process world: each step the batch policy's actions are compared
    with those of one policy object per robot acting on its own row, through a stall recovery
    detour, with the speed guard engaged and clear approaches lowering lambda_s."""
    world = World(make_scenario(scenario, seed))
    n = world.n_robots
    # the shipped methods, as deployed: in these examples robots stall and detour within 150
    # steps, so the recovery's memory is compared too
    options = {}
    batch = make_policy(method, **options)
    batch.reset(n, seed)
    batch.guard = Recording(batch.guard)
    batch.approach = Recording(batch.approach)
    alone = [make_policy(method, **options) for _ in range(n)]
    for p in alone:
        p.reset(1, seed)
        p.approach = Recording(p.approach)
    from hnrn_core.policies.base import to_cmd_vel

    for _ in range(steps):
        if world.all_done:
            break
        o = observe(world)
        a = batch.act(o)
        for i, p in enumerate(alone):
            np.testing.assert_allclose(p.act(row(o, i))[0], a[i], rtol=0, atol=1e-12)
            assert memory(p.recovery) == memory(batch.recovery, i)
        cmd = to_cmd_vel(a, world.config)
        cmd[~o.active] = 0.0
        world.step(cmd)
    assert bool(batch.recovery.detours.sum() >= 1) is detours
    assert bool(batch.guard.engaged >= 1) is guarded
    assert batch.approach.engaged >= 1
    # as many lowered lambda_s on the one-robot path as in the batch
    assert sum(p.approach.engaged for p in alone) == batch.approach.engaged
    assert sum(int(p.recovery.detours[0]) for p in alone) == int(batch.recovery.detours.sum())


ANGLES = st.one_of(st.floats(-10.0, 10.0, allow_nan=False),
                   st.sampled_from([0.0, -0.0, np.pi, -np.pi, np.pi / 2, -np.pi / 2, 2 * np.pi, 3 * np.pi, 1e-300]))
COORDS = st.one_of(st.floats(-6.0, 6.0, allow_nan=False), st.sampled_from([0.0, -0.0, 1.0, -1.0]))


@settings(max_examples=300, deadline=None)
@given(x=COORDS, y=COORDS, yaw=ANGLES, gx=COORDS, gy=COORDS, others=st.integers(0, 20), seed=st.integers(0, 2**31 - 1))
def test_target_controller_one_robot_equals_the_batch(x, y, yaw, gx, gy, others, seed):
    """Including a target on the robot (atan2(0, 0)), straight behind (the wrap at +-pi), yaws
    beyond +-pi, and signed zeros; the robot sits among `others` random rows of a batch."""
    rng = np.random.default_rng(seed)
    pose = np.vstack([[x, y, yaw], np.column_stack([rng.uniform(-6, 6, (others, 2)), rng.uniform(-4, 4, others)])])
    goal = np.vstack([[gx, gy], rng.uniform(-6, 6, (others, 2))])
    batch = target_velocity(pose, goal)
    for i in range(len(pose)):
        assert bits(target_velocity_one(pose[i:i + 1], goal[i:i + 1])).tolist() == bits(batch[i:i + 1]).tolist()


FUSE_VALUES = st.one_of(st.floats(-1.0, 1.0, allow_nan=False), st.sampled_from([0.0, -0.0, 1.0, -1.0, 0.5, -0.25]))


@settings(max_examples=300, deadline=None)
@given(vt=st.tuples(FUSE_VALUES, FUSE_VALUES), vc=st.tuples(FUSE_VALUES, FUSE_VALUES),
       hazard=st.one_of(st.floats(1.0, 10.0), st.sampled_from([1.0, 2.5, 6.0, 10.0])),
       lambdas=st.sampled_from([(1.0, 0.4), (1.0, 1.0), (0.5, 0.25)]), others=st.integers(0, 9),
       seed=st.integers(0, 2**31 - 1))
def test_fusion_one_robot_equals_the_batch(vt, vc, hazard, lambdas, others, seed):
    """Eq 9 with sums on and beyond the clip bounds (e.g. 1 + 0.4 * 2.5 * 1 = 2), signed zeros."""
    rng = np.random.default_rng(seed)
    v_t = np.vstack([vt, rng.uniform(-1, 1, (others, 2))])
    v_c = np.vstack([vc, rng.uniform(-1, 1, (others, 2))])
    h = np.concatenate([[hazard], rng.integers(1, 11, others).astype(float)])
    batch = fuse(v_t, v_c, h, *lambdas)
    for i in range(len(h)):
        assert bits(fuse_one(v_t[i:i + 1], v_c[i:i + 1], h[i:i + 1], *lambdas)).tolist() == bits(batch[i:i + 1]).tolist()
    assert bits(fuse_one(np.array([[np.nan, 0.0]]), v_c[:1], h[:1], *lambdas))[0, 0] == bits(np.nan)  # NaN passes
