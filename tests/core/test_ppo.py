"""PPO pieces: GAE on hand-made trajectories (exact), and one update on a toy batch."""

import numpy as np
import pytest

from hnrn_core.training.ppo import PPO, PPOConfig, gae


def test_gae_terminated_trajectory_exact():
    # r = [1, 0, 2], V = [0.5, 1.0, 1.5], gamma 0.9, lambda 0.8, terminal at the last step:
    # d2 = 2 - 1.5 = 0.5;  d1 = 0 + 0.9 * 1.5 - 1 = 0.35;  d0 = 1 + 0.9 * 1 - 0.5 = 1.4
    # A2 = 0.5;  A1 = 0.35 + 0.72 * 0.5 = 0.71;  A0 = 1.4 + 0.72 * 0.71 = 1.9112
    adv, ret = gae([1, 0, 2], [0.5, 1.0, 1.5], [0, 0, 99.0], [False, False, True], [1, 2, -1], 0.9, 0.8)
    np.testing.assert_allclose(adv, [1.9112, 0.71, 0.5], atol=1e-12)
    np.testing.assert_allclose(ret, [2.4112, 1.71, 2.0], atol=1e-12)


def test_gae_truncated_trajectory_bootstraps():
    # same, but cut by the cap with V(s_3) = 2: d2 = 2 + 0.9 * 2 - 1.5 = 2.3
    adv, _ = gae([1, 0, 2], [0.5, 1.0, 1.5], [0, 0, 2.0], [False, False, False], [1, 2, -1], 0.9, 0.8)
    np.testing.assert_allclose(adv, [1.4 + 0.72 * (0.35 + 0.72 * 2.3), 0.35 + 0.72 * 2.3, 2.3], atol=1e-12)


def test_gae_interleaved_equals_separate():
    rng = np.random.default_rng(0)
    ra, rb = rng.normal(size=3), rng.normal(size=2)
    va, vb = rng.normal(size=3), rng.normal(size=2)
    a_sep, _ = gae(ra, va, [0, 0, 0.7], [0, 0, 0], [1, 2, -1], 0.99, 0.95)
    b_sep, _ = gae(rb, vb, [0, 0], [0, 1], [1, -1], 0.99, 0.95)
    # rows in time order: a0 b0 a1 b1 a2
    r = [ra[0], rb[0], ra[1], rb[1], ra[2]]
    v = [va[0], vb[0], va[1], vb[1], va[2]]
    adv, _ = gae(r, v, [0, 0, 0, 0, 0.7], [0, 0, 0, 1, 0], [2, 3, 4, -1, -1], 0.99, 0.95)
    np.testing.assert_allclose(adv[[0, 2, 4]], a_sep, atol=1e-12)
    np.testing.assert_allclose(adv[[1, 3]], b_sep, atol=1e-12)


def test_gae_rejects_backward_links_and_links_after_termination():
    with pytest.raises(ValueError, match="forward"):
        gae([0, 0], [0, 0], [0, 0], [0, 0], [-1, 0], 0.9, 0.9)
    with pytest.raises(ValueError, match="terminated"):
        gae([0, 0], [0, 0], [0, 0], [1, 0], [1, -1], 0.9, 0.9)


def test_update_moves_mean_towards_advantaged_actions():
    ppo = PPO(3, 2, PPOConfig(hidden=(16,), epochs=20, minibatch=64, lr=3e-3), seed=0)
    rng = np.random.default_rng(1)
    obs = rng.normal(size=(256, 3)).astype(np.float32)
    actions, logp, _ = ppo.act(obs)
    adv = actions[:, 0].astype(np.float64)  # pushing v_x up is good
    import torch

    before = ppo.net.mean(torch.as_tensor(obs))[:, 0].mean().item()
    stats = ppo.update(obs, actions, logp, adv, np.zeros(256))
    after = ppo.net.mean(torch.as_tensor(obs))[:, 0].mean().item()
    assert after > before + 0.05
    assert all(np.isfinite(v) for v in stats.values())
    assert ppo.updates == 20 * 4
