"""Supervised baseline: numpy forward == torch forward, features exact, missing weights clear."""

import math

import numpy as np
import pytest

from hnrn_core.errors import MissingWeights
from hnrn_core.policies.base import Observation
from hnrn_core.policies.numpy_actor import ACTOR_BEAMS, NumpyActor
from hnrn_core.policies.supervised import EXTRA_FEATURES, GOAL_SCALE_M, make_supervised, supervised_features
from hnrn_core.training.supervised import Demonstrations, FitConfig, export_params, fit_mlp


def _obs(n=3, seed=0):
    rng = np.random.default_rng(seed)
    return Observation(scan=rng.uniform(0.12, 3.5, (n, 360)), pose=np.array([[0.0, 0.0, 0.0], [1.0, 1.0, math.pi / 2], [-2.0, 0.0, math.pi]])[:n],
                       velocity=np.array([[0.5, -0.5], [1.0, 0.0], [0.0, 1.0]])[:n], goal=np.array([[3.0, 4.0], [1.0, 3.0], [-22.0, 0.0]])[:n],
                       radius=np.full(n, 0.225), active=np.ones(n, bool))


def test_features_exact():
    f = supervised_features(_obs())
    assert f.shape == (3, ACTOR_BEAMS + EXTRA_FEATURES) and f.dtype == np.float32
    extra = f[:, ACTOR_BEAMS:]
    np.testing.assert_allclose(extra[0], [5.0 / GOAL_SCALE_M, 0.6, 0.8, 0.5, -0.5], atol=1e-6)
    np.testing.assert_allclose(extra[1], [2.0 / GOAL_SCALE_M, 1.0, 0.0, 1.0, 0.0], atol=1e-6)  # target straight ahead
    np.testing.assert_allclose(extra[2], [1.0, 1.0, 0.0, 0.0, 1.0], atol=1e-6)  # 20 m away: clipped to 1
    assert np.all((f[:, :ACTOR_BEAMS] >= 0) & (f[:, :ACTOR_BEAMS] <= 1))


def test_numpy_forward_equals_torch():
    torch = pytest.importorskip("torch")
    from torch import nn

    torch.manual_seed(0)
    net = nn.Sequential(nn.Linear(65, 32), nn.ReLU(), nn.Linear(32, 16), nn.ReLU(), nn.Linear(16, 2), nn.Tanh())
    x = np.random.default_rng(1).uniform(-1, 2, (50, 65)).astype(np.float32)
    with torch.no_grad():
        expected = net(torch.from_numpy(x)).numpy()
    got = NumpyActor.from_params(export_params(net))(x)
    np.testing.assert_allclose(got, expected, atol=1e-5)


def test_fit_learns_a_simple_teacher(tmp_path):
    rng = np.random.default_rng(0)
    x = rng.uniform(0, 1, (2000, 8)).astype(np.float32)
    y = np.tanh(np.stack([x[:, 0] - x[:, 1], x[:, 2] * 2 - 1], axis=1)).astype(np.float32)
    losses = []
    params = fit_mlp(Demonstrations(x, y, 1, 1.0), FitConfig(hidden=(32,), epochs=20, batch=64, lr=3e-3), seed=0,
                     on_epoch=lambda e, u, tr, va, p: losses.append(va))
    assert losses[-1] < 0.2 * losses[0]
    pred = NumpyActor.from_params(params)(x)
    assert float(np.mean((pred - y) ** 2)) < 0.01
    np.savez(tmp_path / "supervised.npz", **params)
    policy = make_supervised(weights_dir=str(tmp_path))
    assert policy.net.input_dim == 8


def test_missing_weights_is_a_user_error(tmp_path):
    with pytest.raises(MissingWeights, match="hnrn train supervised"):
        make_supervised(weights_dir=str(tmp_path))
