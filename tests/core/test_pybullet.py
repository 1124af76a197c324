"""The pybullet backend against the fast world: same scans, same contacts, same trajectories."""

from __future__ import annotations

import math
from dataclasses import asdict

import numpy as np
import pytest

pytest.importorskip("pybullet")

from hnrn_core.pybullet_world import PyBulletWorld, circle_polygon  # noqa: E402
from hnrn_core.policies.target import TargetPolicy  # noqa: E402
from hnrn_core.rollout import run_episode  # noqa: E402
from hnrn_core.scenarios import Obstacles, Scenario, make_scenario  # noqa: E402
from hnrn_core.world import World  # noqa: E402


def both(sc):
    return World(sc), PyBulletWorld(sc)


def scan_agreement(fast, slow, tol=1e-3):
    a, b = fast.scans(), slow.scans()
    return float(np.mean(np.abs(a - b) <= tol)), a, b


def test_urdf_is_a_two_wheeled_base_with_a_caster():
    w = PyBulletWorld(make_scenario("circle-2", 0))
    p, cid = w._p, w._client
    names = {p.getJointInfo(w._robots[0], j, physicsClientId=cid)[1].decode() for j in range(p.getNumJoints(w._robots[0], physicsClientId=cid))}
    assert names == {"wheel_left_joint", "wheel_right_joint", "caster_joint"}
    w.close()


@pytest.mark.parametrize("name, seed", [("random-32", 0), ("obstacles-12", 1), ("hetero-10", 2), ("doorway-10", 3), ("circle-8", 4)])
def test_scans_agree_on_the_same_states(name, seed):
    """Random commands (collisions included) for a few steps; every step's scans compared."""
    sc = make_scenario(name, seed)
    fast, slow = both(sc)
    rng = np.random.default_rng(seed)
    ok = []
    for _ in range(5):
        cmd = np.column_stack([rng.uniform(0.0, 1.0, sc.n_robots), rng.uniform(-1.0, 1.0, sc.n_robots)])
        fast.step(cmd)
        slow.step(cmd)
        frac, a, b = scan_agreement(fast, slow)
        ok.append(frac)
        assert np.all((b >= 0.12) & (b <= 3.5))
    assert np.mean(ok) >= 0.999, ok
    slow.close()


def test_scans_agree_on_random_placements_near_walls_and_obstacles():
    sc = make_scenario("obstacles-16", 5)
    fast, slow = both(sc)
    rng = np.random.default_rng(0)
    fracs = []
    for _ in range(6):
        x, y = rng.uniform(-5.8, 5.8, (2, sc.n_robots))
        yaw = rng.uniform(-math.pi, math.pi, sc.n_robots)
        for w in (fast, slow):
            w.state.x[:], w.state.y[:], w.state.yaw[:] = x, y, yaw
        fracs.append(scan_agreement(fast, slow)[0])
    assert np.mean(fracs) >= 0.999, fracs
    slow.close()


def _pair(starts, radii=None, circles=(), boxes=()):
    starts = np.asarray(starts, float)
    n = starts.shape[0]
    sc = Scenario("pair", 0, starts, np.zeros(n), np.full((n, 2), 5.5), np.full(n, 0.225) if radii is None else radii,
                  Obstacles(circles=np.array(circles, float), boxes=np.array(boxes, float)))
    return both(sc)


@pytest.mark.parametrize("starts, radii, circles, boxes", [
    ([[0.0, 0.0], [0.449, 0.0]], None, (), ()),
    ([[0.0, 0.0], [0.451, 0.0]], None, (), ()),
    ([[0.0, 0.0], [0.0, 0.379]], [0.08, 0.3], (), ()),
    ([[5.776, 0.0], [0.0, -5.774]], None, (), ()),
    ([[0.3, 0.0], [-2.0, 2.0]], None, [[1.0, 0.0, 0.5]], ()),
    ([[0.2, 0.0], [-2.0, 2.0]], None, [[1.0, 0.0, 0.5]], ()),
    ([[math.sqrt(2) + 0.22, 0.0], [0.85, 0.85], [0.9, 0.9]], None, (), [[0.0, 0.0, 1.0, 1.0, math.pi / 4]]),
])
def test_contacts_match_the_fast_world(starts, radii, circles, boxes):
    fast, slow = _pair(starts, None if radii is None else np.array(radii), circles, boxes)
    np.testing.assert_array_equal(slow.collisions(), fast.collisions())
    slow.close()


def test_kinematic_trajectories_agree_under_the_same_commands():
    sc = make_scenario("obstacles-8", 2)
    fast, slow = both(sc)
    a = run_episode(fast, TargetPolicy(), seed=2, max_steps=120, record=True)
    b = run_episode(slow, TargetPolicy(), seed=2, max_steps=120, record=True)
    pa, ca = a.trajectory.arrays()
    pb, cb = b.trajectory.arrays()
    np.testing.assert_array_equal(pa, pb)
    np.testing.assert_array_equal(ca, cb)
    np.testing.assert_array_equal(fast.state.collided, slow.state.collided)
    np.testing.assert_array_equal(fast.state.arrived, slow.state.arrived)
    assert fast.state.collided.any() and fast.state.arrived.any()  # both kinds of contact decisions were taken
    np.testing.assert_equal(asdict(a.metrics), asdict(b.metrics))  # NaN-aware
    # the bodies in pybullet are where the state says
    got = slow.body_poses()
    np.testing.assert_allclose(got[:, :2], slow.state.pose()[:, :2], atol=1e-9)
    assert np.all(np.abs(np.remainder(got[:, 2] - slow.state.yaw + math.pi, 2 * math.pi) - math.pi) < 1e-9)
    slow.close()


def test_circle_polygon_error_is_balanced():
    poly = circle_polygon(0.3)
    vertex_r = np.hypot(*poly.T)
    mid_r = np.hypot(*((poly + np.roll(poly, -1, axis=0)) / 2).T)
    assert vertex_r.max() - 0.3 == pytest.approx(0.3 - mid_r.min(), rel=1e-6)
    assert vertex_r.max() - 0.3 < 2e-5  # r (1 - cos(pi / 256)) / 2


def test_pybullet_env_backends_pass_the_pettingzoo_api_test():
    from pettingzoo.test import parallel_api_test

    from hnrn_core.env import parallel_env

    for backend in ("pybullet", "pybullet-wheeled"):
        parallel_api_test(parallel_env("circle-2", seed=0, backend=backend), num_cycles=8)


def test_pybullet_env_backend_runs():
    from hnrn_core.env import parallel_env

    env = parallel_env("circle-2", seed=0, backend="pybullet")
    obs, _ = env.reset(seed=0)
    fast = parallel_env("circle-2", seed=0)
    fobs, _ = fast.reset(seed=0)
    np.testing.assert_allclose(obs["robot_0"]["scan"], fobs["robot_0"]["scan"], atol=1e-3)
    env.step({a: np.array([0.5, 0.2]) for a in env.agents})
    env.close()


# ---- the wheeled (dynamic) base ---------------------------------------------------------

def _one(start, yaw=0.0, radius=0.225, others=()):
    starts = np.array([start, *others], float)
    n = starts.shape[0]
    sc = Scenario("wheeled", 0, starts, np.r_[yaw, np.zeros(n - 1)], np.full((n, 2), -5.5), np.full(n, radius))
    return PyBulletWorld(sc, base="wheeled")


def test_wheeled_base_drives_and_turns_like_the_unicycle():
    w = _one([0.0, 0.0])
    for _ in range(20):
        w.step([[0.5, 0.0]])
    x, y, yaw = w.state.pose()[0]
    assert abs(x - 1.0) < 0.1 and abs(y) < 0.01 and abs(yaw) < 0.02  # 2 s at 0.5 m/s, minus the start-up
    assert w.state.v[0] == pytest.approx(0.5, abs=0.02)
    w.reset()
    np.testing.assert_allclose(w.body_poses(), [[0.0, 0.0, 0.0]], atol=1e-9)
    for _ in range(10):
        w.step([[0.0, 1.0]])
    assert abs(w.state.yaw[0] - 1.0) < 0.15 and np.hypot(w.state.x[0], w.state.y[0]) < 0.03
    w.close()


def test_wheeled_base_stops_at_a_wall_and_stays():
    w = _one([5.0, 0.0], others=[[0.0, 0.0]])
    for _ in range(15):
        w.step([[1.0, 0.0], [0.0, 0.0]])
    st = w.state
    assert st.collided[0] and not st.collided[1]
    assert st.x[0] + 0.225 == pytest.approx(6.0, abs=2e-3)
    pose = st.pose()[0].copy()
    for _ in range(5):
        w.step([[1.0, 0.0], [0.0, 0.0]])
    np.testing.assert_array_equal(w.state.pose()[0], pose)
    assert np.abs(w.body_poses()[0, :2] - pose[:2]).max() < 2e-3  # the body is pinned there too
    w.close()


def test_wheeled_base_rejects_unknown_bases():
    with pytest.raises(ValueError, match="base"):
        PyBulletWorld(make_scenario("circle-2", 0), base="tracked")
