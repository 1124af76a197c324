"""Exact unit tests of the target controller and the eq-9 fusion; the HNRN policy object's
bookkeeping; and a short roll-out on the shipped weights."""

import numpy as np
import pytest

from hnrn_core.errors import UserError
from hnrn_core.policies.base import Observation
from hnrn_core.policies.hazard import HazardModel
from hnrn_core.policies.hnrn import HNRNPolicy, fuse, make_hnrn
from hnrn_core.policies.numpy_actor import ACTOR_BEAMS, NumpyActor
from hnrn_core.policies.target import target_velocity


def test_target_velocity_eqs_6_to_8():
    pose = np.array([[0, 0, 0], [0, 0, np.pi / 2], [1, 1, np.pi], [0, 0, 0]], float)
    goal = np.array([[1, 0], [1, 0], [0, 1], [0, -1]], float)
    v = target_velocity(pose, goal)
    # ahead; to the right when facing +y; ahead when facing -x; to the right (-90 degrees)
    np.testing.assert_allclose(v, [[1, 0], [0, -1], [1, 0], [0, -1]], atol=1e-12)
    # wrap: bearing +170 deg - yaw -170 deg = 340 deg -> -20 deg
    p = np.array([[0, 0, np.deg2rad(-170)]])
    g = np.array([[np.cos(np.deg2rad(170)), np.sin(np.deg2rad(170))]])
    np.testing.assert_allclose(target_velocity(p, g), [[np.cos(np.deg2rad(-20)), np.sin(np.deg2rad(-20))]], atol=1e-12)


def test_fusion_eq9_lambda1_1_lambda2_04_clipped():
    vt = np.array([[1.0, 0.0], [0.5, 0.5], [0.0, -1.0]])
    vc = np.array([[-1.0, 0.5], [0.25, -0.5], [0.1, 0.2]])
    lam = np.array([1.0, 2.0, 10.0])
    want = np.array([[1 - 0.4, 0.2], [0.5 + 0.2, 0.5 - 0.4], [0.4, -1 + 0.8]])
    np.testing.assert_allclose(fuse(vt, vc, lam), want, atol=1e-12)
    np.testing.assert_allclose(fuse([[1.0, 1.0]], [[1.0, -1.0]], [10.0]), [[1.0, -1.0]])  # 5, -3 clipped


def linear_actor(bias):
    """A zero-weight actor that always outputs tanh(bias)."""
    return NumpyActor({"w0": np.zeros((2, ACTOR_BEAMS)), "b0": np.arctanh(np.asarray(bias, float))})


def obs(n=2):
    return Observation(scan=np.full((n, 360), 3.5), pose=np.zeros((n, 3)), velocity=np.zeros((n, 2)),
                       goal=np.tile([[0.0, 2.0]], (n, 1)), radius=np.full(n, 0.225), active=np.ones(n, bool))


def test_policy_fixed_lambda_and_bookkeeping():
    p = HNRNPolicy(linear_actor([0.5, -0.25]), None, lambda_mode="fixed", fixed_lambda=2.0)
    p.reset(2, 0)
    a = p.act(obs())
    # target straight left (0, 1); 0.4 * 2 * (0.5, -0.25) = (0.4, -0.2)
    np.testing.assert_allclose(a, [[0.4, 0.8], [0.4, 0.8]], atol=1e-12)
    np.testing.assert_allclose(p.last_collision_action, [[0.5, -0.25]] * 2, atol=1e-12)
    np.testing.assert_array_equal(p.last_hazard, [2.0, 2.0])
    p.set_actor_params(linear_actor([0.0, 0.0]).params, version=7)
    assert p.actor_version == 7
    np.testing.assert_allclose(p.act(obs()), [[0.0, 1.0]] * 2, atol=1e-12)


def test_exploration_noise_is_seeded_and_stored():
    p = HNRNPolicy(linear_actor([0.0, 0.0]), None, lambda_mode="fixed", fixed_lambda=1.0, exploration_noise=0.3)
    p.reset(2, 5)
    a1 = p.last_collision_action if p.act(obs()) is not None else None
    p.reset(2, 5)
    p.act(obs())
    np.testing.assert_array_equal(p.last_collision_action, a1)
    assert np.abs(a1).max() > 0


def test_correlated_exploration_noise_is_ar1_with_the_same_std():
    p = HNRNPolicy(linear_actor([0.0, 0.0]), None, lambda_mode="fixed", fixed_lambda=1.0, exploration_noise=0.1,
                   noise_correlation=0.9)
    p.reset(2, 3)
    n = np.array([p._exploration((2, 2)) for _ in range(20000)])  # (T, robots, 2)
    x = n[:, 0, 0]
    assert np.std(x) == pytest.approx(0.1, rel=0.1)
    assert np.corrcoef(x[:-1], x[1:])[0, 1] == pytest.approx(0.9, abs=0.03)
    white = HNRNPolicy(linear_actor([0.0, 0.0]), None, lambda_mode="fixed", fixed_lambda=1.0, exploration_noise=0.1)
    w = np.array([white._exploration((1, 2)) for _ in range(5000)])[:, 0, 0]
    assert abs(np.corrcoef(w[:-1], w[1:])[0, 1]) < 0.05
    with pytest.raises(UserError, match="noise correlation"):
        HNRNPolicy(linear_actor([0.0, 0.0]), None, lambda_mode="fixed", fixed_lambda=1.0, noise_correlation=1.0)


def test_hmm_lambda_is_a_rank():
    k, f = 10, 36
    rng = np.random.default_rng(0)
    hm = HazardModel(np.full(k, 0.1), np.full((k, k), 0.1), rng.random((k, f)), np.full((k, f), 0.1),
                     np.arange(1, k + 1), np.zeros(k))
    p = HNRNPolicy(linear_actor([0.0, 0.0]), hm, lambda_mode="rank")
    p.reset(2, 0)
    p.act(obs())
    assert set(p.last_hazard.tolist()) <= set(range(1, 11))
    with pytest.raises(UserError):
        HNRNPolicy(linear_actor([0.0, 0.0]), None, lambda_mode="rank")
    with pytest.raises(UserError):
        HNRNPolicy(linear_actor([0.0, 0.0]), hm, lambda_mode="fixed")


def test_missing_weights_is_a_user_error(tmp_path):
    with pytest.raises(UserError, match="hnrn train"):
        make_hnrn(weights_dir=tmp_path)


def test_shipped_hnrn_is_collision_free_on_circle_4():
    from hnrn_core.rollout import run_scenario

    for seed in (0, 1):
        m = run_scenario("circle-4", make_hnrn(), seed=seed, max_steps=300).metrics
        assert m.collision_rate == 0.0, m


def test_shipped_hnrn_brings_every_robot_home_on_circle_4_and_8():
    # The shipped actor + HMM on the evaluation's own scenarios (20/20 episodes of circle-4 and
    # circle-8 succeed at seeds 0-19, see docs/results.md); two of each here, full 60 s cap.
    from hnrn_core.rollout import run_scenario

    for name in ("circle-4", "circle-8"):
        for seed in (0, 1):
            m = run_scenario(name, make_hnrn(), seed=seed).metrics
            assert m.success and m.collision_rate == 0.0, (name, seed, m)


def test_plus_actor_sees_scan_target_command_and_velocity():
    from hnrn_core.policies.hnrn import PLUS_EXTRA, HNRNPlusPolicy, residual_input

    o = obs()
    o = Observation(scan=o.scan, pose=o.pose, velocity=np.array([[0.5, -1.0], [0.0, 0.0]]), goal=o.goal,
                    radius=o.radius, active=o.active)
    x = residual_input(o, target_velocity(o.pose, o.goal))
    assert x.shape == (2, ACTOR_BEAMS + PLUS_EXTRA)
    np.testing.assert_allclose(x[0, ACTOR_BEAMS:], [0.0, 1.0, 0.5, -1.0], atol=1e-7)
    w = np.zeros((2, ACTOR_BEAMS + PLUS_EXTRA))
    w[1, ACTOR_BEAMS + 1] = 1.0  # turn = target's turn command
    p = HNRNPlusPolicy(NumpyActor({"w0": w, "b0": np.zeros(2)}), None, lambda_mode="fixed", fixed_lambda=1.0)
    p.reset(2, 0)
    np.testing.assert_allclose(p.act(o), [[0.0, 1.0]] * 2, atol=1e-12)  # 1 + 0.4 * tanh(1), clipped
    np.testing.assert_allclose(p.last_collision_action[:, 1], np.tanh(1.0))
