"""e2e-rl baseline: hybrid reward values, laser history, numpy == torch, a tiny training run."""

import subprocess
import sys

import numpy as np
import pytest

from hnrn_core.errors import MissingWeights
from hnrn_core.policies.base import Observation
from hnrn_core.policies.e2e_rl import E2EInput, E2EInputConfig, E2EPolicy, make_e2e_rl, target_features
from hnrn_core.training.hybrid_reward import HybridReward


def test_hybrid_reward_exact_values():
    r = HybridReward()
    prev = np.array([5.0, 5.0, 0.35, 2.0, 2.0, 2.0])
    now = np.array([4.9, 5.1, 0.25, 1.9, 2.0, 2.0])
    arrived = np.array([0, 0, 1, 0, 0, 0], bool)
    collided = np.array([0, 0, 0, 1, 0, 0], bool)
    w = np.array([0.0, 0.5, 0.0, 0.0, 1.2, -1.0])
    np.testing.assert_allclose(r(prev, now, arrived, collided, w),
                               [2.5 * 0.1, -2.5 * 0.1, 15.0, 2.5 * 0.1 - 15.0, -0.12, 0.0], atol=1e-12)


def _obs(scan, pose=((0.0, 0.0, 0.0),), goal=((3.0, 0.0),), vel=((0.5, -0.5),)):
    n = len(pose)
    return Observation(scan=np.asarray(scan, float), pose=np.asarray(pose, float), velocity=np.asarray(vel, float),
                       goal=np.asarray(goal, float), radius=np.full(n, 0.225), active=np.ones(n, bool))


def test_target_features_in_robot_frame():
    f = target_features([[1.0, 1.0, np.pi / 2]], [[1.0, 4.0]], [[0.5, -0.25]])
    np.testing.assert_allclose(f[0], [3.0 / 6.0, 1.0, 0.0, 0.5, -0.25], atol=1e-6)
    f = target_features([[0.0, 0.0, 0.0]], [[0.0, 2.0]], [[0.0, 0.0]])
    np.testing.assert_allclose(f[0, 1:3], [0.0, 1.0], atol=1e-6)


def test_history_repeats_first_frame_then_shifts_and_reset_clears():
    cfg = E2EInputConfig(beams=4, history=3)
    inp = E2EInput(cfg, 1)
    scans = [np.full((1, 8), v) for v in (1.0, 2.0, 3.0)]
    x1 = inp(_obs(scans[0]))
    np.testing.assert_allclose(x1[0, :12], np.full(12, 1.0 / 3.5), rtol=1e-6)
    inp(_obs(scans[1]))
    x3 = inp(_obs(scans[2]))
    np.testing.assert_allclose(x3[0, :12], np.repeat([3.0, 2.0, 1.0], 4) / 3.5, rtol=1e-6)
    assert x3.shape == (1, cfg.dim)
    inp.reset(1)
    np.testing.assert_allclose(inp(_obs(scans[2]))[0, :12], np.full(12, 3.0 / 3.5), rtol=1e-6)


def test_numpy_inference_matches_torch():
    import torch

    from hnrn_core.training.ppo import PPO

    cfg = E2EInputConfig()
    ppo = PPO(cfg.dim, 2, seed=3)
    x = np.random.default_rng(0).uniform(0, 1, (64, cfg.dim)).astype(np.float32)
    pol = E2EPolicy(ppo.actor_params(), cfg)
    with torch.no_grad():
        ref = ppo.net.mean(torch.as_tensor(x)).numpy()
    np.testing.assert_allclose(pol.actor(x), ref, atol=1e-6)


def test_inference_path_does_not_import_torch():
    code = ("import sys, hnrn_core.policies.e2e_rl, hnrn_core.policies.two_stage; "
            "bad = [m for m in ('torch', 'numba') if m in sys.modules]; assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_missing_weights_is_a_user_error(tmp_path):
    with pytest.raises(MissingWeights, match="hnrn train e2e-rl"):
        make_e2e_rl(weights_dir=tmp_path)


@pytest.mark.slow
def test_tiny_training_run_writes_log_weights_and_resumes(tmp_path):
    from hnrn_core.policies.registry import make_policy
    from hnrn_core.rollout import run_scenario
    from hnrn_core.training.e2e_rl import LOG_COLUMNS, E2ETrainConfig, train_e2e_rl
    from hnrn_core.training.logs import read_csv
    from hnrn_core.training.ppo import PPOConfig

    cfg = E2ETrainConfig(iterations=2, rows_per_iteration=256, worlds=2, scenarios=("circle-2", "random-4"), episode_cap=50,
                         eval_scenario="circle-2", eval_every=1, eval_episodes=1, checkpoint_every=1,
                         run_dir=str(tmp_path / "run"), weights_out=str(tmp_path / "w" / "e2e_rl.npz"),
                         ppo=PPOConfig(hidden=(32,), minibatch=128, epochs=1))
    train_e2e_rl(cfg, progress=False)
    log = read_csv(tmp_path / "run" / "log.csv")
    assert list(log) == LOG_COLUMNS and len(log["update"]) == 2
    assert 2 <= log["update"][0] < log["update"][1]  # >= 256 rows per batch -> >= 2 minibatches of 128
    assert all(0 <= s <= 1 for s in log["eval_success_rate"])
    assert (tmp_path / "run" / "curves.png").stat().st_size > 1000
    assert "e2e_rl.npz" in (tmp_path / "w" / "MANIFEST.json").read_text()
    cfg.iterations = 3
    train_e2e_rl(cfg, resume=True, progress=False)
    resumed = read_csv(tmp_path / "run" / "log.csv")
    assert resumed["update"][:2] == log["update"] and resumed["update"][2] > log["update"][1]
    assert resumed["iteration"] == [1.0, 2.0, 3.0]
    pol = make_policy("e2e-rl", weights_dir=tmp_path / "w")
    res = run_scenario("circle-2", pol, seed=0, max_steps=20)
    assert res.metrics.steps == 20 or res.world.all_done


def test_rollout_links_each_row_to_the_same_robots_next_step():
    """next_index must join a robot's consecutive steps: the next row's older laser frame is this
    row's newest one (the history shifts by one frame per step)."""
    from hnrn_core.training.e2e_rl import E2ETrainConfig, E2ETrainer
    from hnrn_core.training.ppo import PPOConfig

    cfg = E2ETrainConfig(rows_per_iteration=600, worlds=2, scenarios=("circle-4", "random-6"), episode_cap=40,
                         ppo=PPOConfig(hidden=(16,)))
    trainer = E2ETrainer(cfg)
    captured = {}
    import hnrn_core.training.e2e_rl as mod

    real_gae = mod.gae

    def spy(r, v, nv, term, nxt, gamma, lam):
        captured.update(nxt=np.asarray(nxt), term=np.asarray(term))
        return real_gae(r, v, nv, term, nxt, gamma, lam)

    mod.gae = spy
    try:
        batch = trainer.collect()
    finally:
        mod.gae = real_gae
    obs, nxt, b = batch["obs"], captured["nxt"], cfg.input.beams
    linked = np.flatnonzero(nxt >= 0)
    assert linked.size > 300 and captured["term"].any()  # episodes of 40 steps: some robots end, most continue
    np.testing.assert_array_equal(obs[nxt[linked], b:2 * b], obs[linked, :b])
    assert np.all(nxt[captured["term"]] == -1)
