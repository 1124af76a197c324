"""Target-aware DDPG actors (two-stage, ddpg-hybrid) and the Fig 4 regimes' trainer."""

import json

import numpy as np
import pytest

from hnrn_core.errors import MissingWeights, UserError
from hnrn_core.policies.base import Observation
from hnrn_core.policies.numpy_actor import ACTOR_BEAMS, NumpyActor
from hnrn_core.policies.two_stage import INPUT_DIM, TargetAwarePolicy, make_two_stage, target_aware_input
from hnrn_core.training.regimes import single_target_scenario


def _obs(n=2):
    return Observation(scan=np.full((n, 360), 3.5), pose=np.array([[0.0, 0.0, 0.0], [1.0, 1.0, np.pi]])[:n],
                       velocity=np.array([[1.0, 0.5], [0.0, -1.0]])[:n], goal=np.array([[0.0, 3.0], [-2.0, 1.0]])[:n],
                       radius=np.full(n, 0.225), active=np.ones(n, bool))


def test_target_aware_input_is_scan_then_target():
    x = target_aware_input(_obs())
    assert x.shape == (2, INPUT_DIM) == (2, ACTOR_BEAMS + 5)
    np.testing.assert_allclose(x[:, :ACTOR_BEAMS], 1.0)
    np.testing.assert_allclose(x[0, ACTOR_BEAMS:], [0.5, 0.0, 1.0, 1.0, 0.5], atol=1e-6)  # target to the left
    np.testing.assert_allclose(x[1, ACTOR_BEAMS:], [0.5, 1.0, 0.0, 0.0, -1.0], atol=1e-6)  # target ahead


def test_policy_noise_and_recorded_action():
    rng = np.random.default_rng(0)
    params = {"w0": rng.normal(size=(8, INPUT_DIM)), "b0": np.zeros(8), "w1": rng.normal(size=(2, 8)), "b1": np.zeros(2)}
    pol = TargetAwarePolicy(NumpyActor.from_params(params), exploration_noise=0.5, seed=1)
    pol.reset(2, 1)
    a = pol.act(_obs())
    assert a.shape == (2, 2) and np.all(np.abs(a) <= 1.0)
    np.testing.assert_array_equal(a, pol.last_collision_action)
    clean = NumpyActor.from_params(params)(pol.last_actor_input)
    assert not np.allclose(a, clean)


def test_numpy_actor_matches_torch_ddpg_actor():
    import torch

    from hnrn_core.training.ddpg import DDPG

    agent = DDPG(INPUT_DIM, 2, seed=0)
    x = np.random.default_rng(0).uniform(0, 1, (32, INPUT_DIM)).astype(np.float32)
    with torch.no_grad():
        ref = agent.actor(torch.as_tensor(x)).numpy()
    np.testing.assert_allclose(NumpyActor.from_params(agent.actor_params())(x), ref, atol=1e-6)


def test_single_target_scenario_is_one_robot_with_a_near_target():
    for seed in range(50):
        sc = single_target_scenario(seed)
        assert sc.n_robots == 1 and sc.obstacles.circles.shape[0] == 0 and sc.obstacles.boxes.shape[0] == 0
        d = np.hypot(*(sc.goals[0] - sc.starts[0]))
        assert d <= 4.0 + 1e-9 and np.all(np.abs(sc.goals) <= 5.5)


def test_missing_and_wrong_weights(tmp_path):
    with pytest.raises(MissingWeights, match="hnrn train two-stage"):
        make_two_stage(weights_dir=tmp_path)
    NumpyActor.from_params({"w0": np.zeros((2, ACTOR_BEAMS)), "b0": np.zeros(2)}).save_npz(tmp_path / "two_stage.npz")
    with pytest.raises(UserError, match="needs 65"):
        make_two_stage(weights_dir=tmp_path)


@pytest.mark.slow
def test_tiny_two_stage_run_via_cli(tmp_path):
    from hnrn_core.policies.registry import make_policy
    from hnrn_core.training.logs import read_csv
    from tools.cli import main

    run, out = tmp_path / "run", tmp_path / "w"
    rc = main(["train", "ddpg", "--regime", "two-stage", "--updates", "40", "--learning-starts", "128", "--worlds", "1",
               "--scenarios", "ring-8", "--eval-every", "20", "--eval-episodes", "1", "--checkpoint-every", "20",
               "--run-dir", str(run), "--out", str(out)])
    assert rc == 0
    log = read_csv(run / "train.csv")
    assert log["update"][-1] == 40 and {"actor_loss", "critic_loss", "reward", "eval_success_rate", "wall_s"} <= set(log)
    assert json.loads((run / "regime.json").read_text())["stage1_updates"] == 13
    entry = json.loads((out / "MANIFEST.json").read_text())["two_stage.npz"]
    assert entry["seed"] == 0 and "--regime two-stage" in entry["command"]
    pol = make_policy("two-stage", weights_dir=out)
    pol.reset(2, 0)
    assert pol.act(_obs()).shape == (2, 2)
