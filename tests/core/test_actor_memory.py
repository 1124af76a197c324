"""The memory actor's input: scan history, the fusion's terms, and the same values batch or one robot."""

from __future__ import annotations

import numpy as np

from hnrn_core.policies.actor_memory import (HISTORY, LAMBDA_SCALE, MEMORY_DIM, ScanHistory, is_memory_actor,
                                             memory_features)
from hnrn_core.policies.base import Observation
from hnrn_core.policies.hnrn import HNRNPolicy
from hnrn_core.policies.numpy_actor import ACTOR_BEAMS, NumpyActor, actor_input


def _actor(dim: int, seed: int = 0) -> NumpyActor:
    rng = np.random.default_rng(seed)
    sizes = [dim, 16, 2]
    params = {}
    for i in range(2):
        params[f"w{i}"] = rng.standard_normal((sizes[i + 1], sizes[i])).astype(np.float32) / np.sqrt(sizes[i])
        params[f"b{i}"] = rng.standard_normal(sizes[i + 1]).astype(np.float32) * 0.1
    return NumpyActor(params)


def _obs(scans, n=2, goal=(3.0, 0.0)) -> Observation:
    return Observation(scan=np.asarray(scans, float), pose=np.zeros((n, 3)), velocity=np.tile([0.5, -0.25], (n, 1)),
                       goal=np.tile(goal, (n, 1)), radius=np.full(n, 0.225), active=np.ones(n, bool))


def test_history_repeats_the_first_frame_then_shifts_newest_first():
    h = ScanHistory(3)
    f = [np.full((1, 4), float(k)) for k in range(4)]
    np.testing.assert_array_equal(h.push(f[0]), [[0] * 12])
    np.testing.assert_array_equal(h.push(f[1]), [[1] * 4 + [0] * 8])
    np.testing.assert_array_equal(h.peek(f[2]), [[2] * 4 + [1] * 4 + [0] * 4])
    # peek keeps nothing: the next push shifts from the frames pushed so far
    np.testing.assert_array_equal(h.push(f[3]), [[3] * 4 + [1] * 4 + [0] * 4])
    h.reset()
    np.testing.assert_array_equal(h.push(f[2]), [[2] * 12])


def test_memory_features_layout():
    stack = np.arange(2 * HISTORY * ACTOR_BEAMS, dtype=np.float32).reshape(2, -1) / 1000
    x = memory_features(stack, [[0.6, 0.8], [1.0, 0.0]], [[0.5, -1.0], [0.0, 0.0]], [5.0, 1.0], v_max_mps=0.5)
    assert x.shape == (2, MEMORY_DIM) and x.dtype == np.float32
    np.testing.assert_array_equal(x[:, : HISTORY * ACTOR_BEAMS], stack)
    np.testing.assert_allclose(x[0, -5:], [0.6, 0.8, 1.0, -1.0, 5.0 / LAMBDA_SCALE], rtol=1e-6)
    np.testing.assert_allclose(x[1, -5:], [1.0, 0.0, 0.0, 0.0, 1.0 / LAMBDA_SCALE], rtol=1e-6)
    assert is_memory_actor(MEMORY_DIM) and not is_memory_actor(ACTOR_BEAMS)


def test_policy_feeds_the_memory_actor_its_history_and_the_lambda_it_is_weighted_by():
    pol = HNRNPolicy(_actor(MEMORY_DIM), None, lambda_mode="fixed", fixed_lambda=4.0)
    assert pol.memory
    pol.reset(2)
    near = np.full((2, 360), 3.5)
    near[:, :10] = 0.5
    far = np.full((2, 360), 3.5)
    pol.act(_obs(far))
    pol.act(_obs(near))
    x = pol.last_actor_input
    frames = x[:, : HISTORY * ACTOR_BEAMS].reshape(2, HISTORY, ACTOR_BEAMS)
    np.testing.assert_array_equal(frames[:, 0], actor_input(near, 3.5))
    np.testing.assert_array_equal(frames[:, 1], actor_input(far, 3.5))
    np.testing.assert_array_equal(frames[:, 2], actor_input(far, 3.5))
    np.testing.assert_allclose(x[:, -1], 0.4)
    np.testing.assert_allclose(x[:, -3:-1], [[0.5, -0.25]] * 2)
    # the peeked next input is what the next act() computes from the same observation
    peek = pol.peek_actor_input(_obs(far))
    pol.act(_obs(far))
    np.testing.assert_array_equal(peek, pol.last_actor_input)


def test_scan_only_actor_sees_the_present_scan_only():
    pol = HNRNPolicy(_actor(ACTOR_BEAMS), None, lambda_mode="fixed", fixed_lambda=4.0)
    assert not pol.memory
    scans = np.full((2, 360), 2.0)
    pol.act(_obs(scans))
    np.testing.assert_array_equal(pol.last_actor_input, actor_input(scans, 3.5))


def test_one_robot_rows_equal_the_batch():
    """An agent process (N = 1) keeps its own history and acts as its row of the batch does."""
    rng = np.random.default_rng(3)
    batch = HNRNPolicy(_actor(MEMORY_DIM, 1), None, lambda_mode="fixed", fixed_lambda=3.0)
    ones = [HNRNPolicy(_actor(MEMORY_DIM, 1), None, lambda_mode="fixed", fixed_lambda=3.0) for _ in range(2)]
    batch.reset(2)
    for p in ones:
        p.reset(1)
    for _ in range(5):
        scans = rng.uniform(0.2, 3.5, (2, 360))
        obs = _obs(scans)
        want = batch.act(obs)
        for i, p in enumerate(ones):
            o = Observation(scan=scans[i:i + 1], pose=obs.pose[i:i + 1], velocity=obs.velocity[i:i + 1],
                            goal=obs.goal[i:i + 1], radius=obs.radius[i:i + 1], active=obs.active[i:i + 1])
            np.testing.assert_allclose(p.act(o), want[i:i + 1], atol=1e-12)
