"""DAgger of ORCA into the memory actor: the labels, one small run, and the engagement counts."""

from __future__ import annotations

import numpy as np
import pytest

from hnrn_core.policies.actor_memory import MEMORY_DIM
from hnrn_core.policies.hnrn import LAMBDA2, WEIGHTS_DIR, additions, fuse, HNRNPolicy
from hnrn_core.policies.hazard import HazardModel
from hnrn_core.policies.numpy_actor import NumpyActor
from hnrn_core.training.distill import DistillConfig, distill, orca_labels


def test_label_makes_eq9_give_the_expert_command_where_it_can():
    rng = np.random.default_rng(0)
    v_t = rng.uniform(-1, 1, (200, 2))
    u = rng.uniform(-1, 1, (200, 2))
    lam = rng.uniform(1, 10, 200)
    y, w = orca_labels(u, v_t, lam, LAMBDA2)
    assert y.min() >= -1 and y.max() <= 1
    np.testing.assert_allclose(w, (LAMBDA2 * lam) ** 2, rtol=1e-6)
    reachable = np.all(np.abs((u - v_t) / (LAMBDA2 * lam[:, None])) <= 1, axis=1)
    assert reachable.sum() > 50
    np.testing.assert_allclose(fuse(v_t, y, lam)[reachable], u[reachable], atol=1e-6)
    # out of reach: the label saturates towards the expert command
    out = ~reachable
    assert np.all(np.sign(y[out]) == np.sign(u[out] - v_t[out]) + (y[out] == 0))


@pytest.mark.slow
def test_small_distillation_fits_and_anchors_the_actor():
    import torch

    from hnrn_core.training.training_scenarios import training_scenario
    from hnrn_core.training.ddpg import DDPG, DDPGConfig
    from hnrn_core.training.memory import memory_student

    torch.set_num_threads(1)
    hmm = HazardModel.load(WEIGHTS_DIR / "hmm.npz")
    agent = DDPG(MEMORY_DIM, 2, DDPGConfig(hidden=(32, 32)), seed=0)
    before = agent.actor_params()
    rounds = []
    fit = distill(agent, lambda a: memory_student(a, hmm), lambda e, s: training_scenario("ring-4", s),
                  DistillConfig(rounds=2, episodes=1, max_steps=40, fit_updates=100, batch_size=64), seed=0,
                  progress=rounds.append)
    assert [r["expert_share"] for r in rounds] == [1.0, 0.5]
    assert rounds[1]["rows"] > rounds[0]["rows"] > 0 and fit.rows == rounds[1]["rows"]
    assert np.isfinite(fit.mse)
    after = agent.actor_params()
    assert not np.allclose(before["w0"], after["w0"])
    np.testing.assert_array_equal(agent.anchor.net[0].weight.detach().numpy(), after["w0"])


def test_engagement_counts_the_clear_approach_of_a_robot_alone():
    """One robot 2 m from its target in open space: the clear approach lowers lambda_s every
    step; nothing stalls, nothing is near enough for the guard."""
    from hnrn_core.policies.base import Observation

    rng = np.random.default_rng(0)
    params = {"w0": rng.standard_normal((8, MEMORY_DIM)).astype(np.float32) * 0.01, "b0": np.zeros(8, np.float32),
              "w1": rng.standard_normal((2, 8)).astype(np.float32) * 0.01, "b1": np.zeros(2, np.float32)}
    pol = HNRNPolicy(NumpyActor(params), None, lambda_mode="fixed", fixed_lambda=5.0, **additions())
    pol.reset(1)
    obs = Observation(scan=np.full((1, 360), 3.5), pose=np.zeros((1, 3)), velocity=np.zeros((1, 2)),
                      goal=np.array([[2.0, 0.0]]), radius=np.array([0.225]), active=np.array([True]))
    for _ in range(4):
        pol.act(obs)
    shares = pol.engagement.shares()
    assert pol.engagement.steps == 4
    assert shares == {"recovery_share": 0.0, "approach_share": 1.0, "guard_share": 0.0}
