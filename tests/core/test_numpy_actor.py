"""The numpy actor equals the torch actor; the agent inference path imports neither torch nor numba."""

import subprocess
import sys

import numpy as np
import pytest
import torch

from hnrn_core.policies.numpy_actor import ACTOR_BEAMS, NumpyActor, actor_input
from hnrn_core.training.ddpg import DDPG, DDPGConfig


def test_numpy_actor_matches_torch(tmp_path):
    agent = DDPG(ACTOR_BEAMS, 2, DDPGConfig(hidden=(64, 32)), seed=3)
    x = np.random.default_rng(0).random((50, ACTOR_BEAMS)).astype(np.float32)
    want = agent.act(x)
    na = NumpyActor.from_params(agent.actor_params())
    np.testing.assert_allclose(na(x), want, atol=1e-6)
    na.save_npz(tmp_path / "actor.npz")
    np.testing.assert_allclose(NumpyActor.from_npz(tmp_path / "actor.npz")(x), want, atol=1e-6)
    assert np.all(np.abs(na(x)) <= 1.0)


def test_actor_input_min_pools_centred_sectors():
    scan = np.full((2, 360), 3.5)
    scan[0, 359] = 1.75  # just right of straight ahead: sector 0 (beams -3..2)
    scan[1, 3] = 0.35  # first beam of sector 1
    x = actor_input(scan, 3.5)
    assert x.shape == (2, ACTOR_BEAMS) and x.dtype == np.float32
    assert x[0, 0] == pytest.approx(0.5) and x[1, 1] == pytest.approx(0.1)
    assert (x == 1.0).sum() == 2 * ACTOR_BEAMS - 2
    with pytest.raises(ValueError, match="multiple"):
        actor_input(np.ones((1, 7)), 3.5)


AGENT_PATH = r"""
import sys, numpy as np
from hnrn_core.policies.hnrn import make_hnrn
from hnrn_core.policies.base import Observation
p = make_hnrn()
p.reset(1, 0)
obs = Observation(scan=np.full((1, 360), 3.5), pose=np.zeros((1, 3)), velocity=np.zeros((1, 2)),
                  goal=np.array([[1.0, 1.0]]), radius=np.array([0.225]), active=np.array([True]))
a = p.act(obs)
assert a.shape == (1, 2) and np.all(np.abs(a) <= 1)
print(sorted(m for m in ("torch", "numba", "hmmlearn", "sklearn") if m in sys.modules))
"""


def test_agent_inference_imports_no_torch_or_numba():
    out = subprocess.run([sys.executable, "-c", AGENT_PATH], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
