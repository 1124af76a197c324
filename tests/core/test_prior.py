"""The scripted avoidances (turn-and-drive, corridor), their imitation, and critic-only DDPG warm-up."""

import numpy as np
import pytest
import torch

from hnrn_core.policies.registry import make_policy
from hnrn_core.errors import UserError
from hnrn_core.policies.scripted import CorridorAvoidance, TurnAndDrive, scripted_avoidance
from hnrn_core.rollout import run_scenario
from hnrn_core.training.ddpg import DDPG, DDPGConfig
from hnrn_core.training.transitions import Transition

OPEN = 3.5


def scan_with(beams: dict[int, float]) -> np.ndarray:
    s = np.full((1, 360), OPEN)
    for k, r in beams.items():
        s[0, k] = r
    return s


def test_turn_and_drive_exact_values():
    avoid = TurnAndDrive()
    np.testing.assert_allclose(avoid(np.full((2, 360), 1.31)), 0.0)  # nothing within 1.3 m: no correction
    # straight ahead at 0.4 m: full brake and full right turn
    np.testing.assert_allclose(avoid(scan_with({0: 0.4})), [[-1.0, -1.0]])
    # on the left at 1.0 m (90 degrees: beside, not front-left): drive on, no turn
    np.testing.assert_allclose(avoid(scan_with({90: 1.0})), [[(1.3 - 1.0) / 0.7, 0.0]])
    # ahead-left at 30 degrees, 1.0 m: turn right, and drive past a little
    np.testing.assert_allclose(avoid(scan_with({30: 1.0})), [[0.3 * (1.3 - 1.0) / 0.7, -(1.3 - 1.0) / 0.7]])
    np.testing.assert_allclose(TurnAndDrive(drive_past=0.0)(scan_with({30: 1.0})), [[0.0, -(1.3 - 1.0) / 0.7]])
    # right side (front-right at -45 degrees) never turns: the right turn keeps it clear
    np.testing.assert_allclose(avoid(scan_with({315: 0.9}))[0, 1], 0.0)
    # close behind: forward
    np.testing.assert_allclose(avoid(scan_with({180: 0.45})), [[1.0, 0.0]])


def test_turn_and_drive_properties():
    rng = np.random.default_rng(0)
    scans = rng.uniform(0.12, OPEN, (400, 360))
    a = TurnAndDrive()(scans)
    assert a.shape == (400, 2) and np.all(np.isfinite(a))
    assert np.all(a[:, 1] <= 0.0) and np.all(a[:, 1] >= -1.0)  # only ever turns right
    # moving an obstacle nearer never lessens the turn
    nearer = TurnAndDrive()(np.minimum(scans, scans * 0.8))
    assert np.all(nearer[:, 1] <= a[:, 1] + 1e-12)


def test_corridor_exact_values():
    avoid = CorridorAvoidance()
    np.testing.assert_allclose(avoid(np.full((2, 360), 3.5)), 0.0)
    # dead ahead, gap 0.6 - 0.225 = 0.375 m: turn left (the centre line counts as right) at full
    # closeness, brake (0.45 - 0.375) / 0.25 = 0.3
    np.testing.assert_allclose(avoid(scan_with({0: 0.6})), [[-0.3, 1.0]])
    # beside on the left at 0.6 m (90 degrees): outside the path and its 0.15 m fade, nothing
    np.testing.assert_allclose(avoid(scan_with({90: 0.6})), [[0.0, 0.0]])
    # ahead-right, 1.0 m at -10 degrees: y = -0.174 (inside), gap 0.985 - 0.225 = 0.760 m:
    # turn left with closeness (1.0 - 0.760) / 0.6, no brake
    x, y = np.cos(np.radians(-10)), np.sin(np.radians(-10))
    np.testing.assert_allclose(avoid(scan_with({350: 1.0})), [[0.0, (1.0 - (x - 0.225)) / 0.6]], atol=1e-12)
    # at the corridor's fading edge: 0.3 m outside the 0.375 m half-width -> weight 0; 0.075 m
    # outside -> weight 0.5
    r = 0.675 / np.sin(np.radians(30))
    assert avoid(scan_with({30: r}))[0, 1] == 0.0
    y_edge = 0.375 + 0.075
    k = 20
    r = y_edge / np.sin(np.radians(k))
    gap = r * np.cos(np.radians(k)) - 0.225
    np.testing.assert_allclose(avoid(scan_with({k: r}))[0, 1], -0.5 * np.clip((1.0 - gap) / 0.6, 0, 1), atol=1e-12)
    # close behind: forward
    np.testing.assert_allclose(avoid(scan_with({180: 0.45})), [[1.0, 0.0]])


def test_corridor_properties():
    rng = np.random.default_rng(0)
    scans = rng.uniform(0.12, OPEN, (400, 360))
    a = CorridorAvoidance()(scans)
    assert a.shape == (400, 2) and np.all(np.isfinite(a)) and np.all(np.abs(a) <= 1.0)
    # mirror symmetry: a scan mirrored left-right gives the mirrored turn (except on the centre
    # line, which counts as right): use scans with nothing on the centre beams 0 and 180
    scans[:, [0, 180]] = OPEN
    a = CorridorAvoidance()(scans)
    b = CorridorAvoidance()(scans[:, (-np.arange(360)) % 360])
    np.testing.assert_allclose(b[:, 0], a[:, 0])
    np.testing.assert_allclose(b[:, 1], -a[:, 1])
    # continuity: a small change of one range moves the command a little
    k = rng.integers(0, 360, 400)
    bumped = scans.copy()
    bumped[np.arange(400), k] *= 1.001
    assert np.abs(CorridorAvoidance()(bumped) - CorridorAvoidance()(scans)).max() < 0.05


def test_corridor_two_robots_head_on_turn_the_same_way():
    """A half-turn keeps left on the left: two robots 1 m apart, facing each other, offset
    sideways, each see the other on the same side of their own heading and turn the same way
    (away from it), so they pass each other instead of mirroring into a collision."""
    from hnrn_core.scenarios.base import Scenario
    from hnrn_core.world import World

    for offset in (0.1, -0.1, 0.3):
        sc = Scenario(name="head-on", seed=0, starts=np.array([[-0.5, offset / 2], [0.5, -offset / 2]]),
                      yaws=np.array([0.0, np.pi]), goals=np.array([[3.0, 0.0], [-3.0, 0.0]]), radii=np.full(2, 0.225))
        turn = CorridorAvoidance()(World(sc).scans())[:, 1]
        # offset > 0: the other robot is on each one's right, both turn left (counter-clockwise)
        assert np.all(np.sign(turn) == np.sign(offset)) and np.all(np.abs(turn) > 0.02), (offset, turn)
        assert turn[0] == pytest.approx(turn[1], abs=1e-9)  # mirror images of each other


def test_scripted_avoidance_by_name():
    assert isinstance(scripted_avoidance("corridor"), CorridorAvoidance)
    assert isinstance(make_policy("hnrn-scripted", avoidance="corridor").avoidance, CorridorAvoidance)
    with pytest.raises(UserError, match="unknown scripted avoidance 'nope'"):
        scripted_avoidance("nope")


def test_scripted_hierarchy_solves_a_head_on_circle():
    m = run_scenario("circle-4", make_policy("hnrn-scripted"), seed=0).metrics
    assert m.success and m.collision_rate == 0.0


def test_critic_only_updates_leave_the_actor_alone():
    cfg = DDPGConfig(critic_lr=1e-3, batch_size=32, hidden=(16,), buffer_size=1000)
    agent = DDPG(6, 2, cfg, seed=0)
    rng = np.random.default_rng(1)
    rows = rng.random((128, 6)).astype(np.float32)
    agent.add(Transition(rows, rng.uniform(-1, 1, (128, 2)), rng.random(128), rows, np.zeros(128), np.zeros(128)))
    actor = {k: v.clone() for k, v in agent.actor.state_dict().items()}
    target = {k: v.clone() for k, v in agent.actor_target.state_dict().items()}
    critic = {k: v.clone() for k, v in agent.critic.state_dict().items()}
    agent.update(10, train_actor=False)
    for k, v in agent.actor.state_dict().items():
        torch.testing.assert_close(v, actor[k], rtol=0, atol=0)
        torch.testing.assert_close(agent.actor_target.state_dict()[k], target[k], rtol=0, atol=0)
    assert any(not torch.equal(v, critic[k]) for k, v in agent.critic.state_dict().items())
    agent.update(10)
    assert any(not torch.equal(v, actor[k]) for k, v in agent.actor.state_dict().items())


def test_imitation_fits_the_prior_and_trainer_keeps_it_across_resume(tmp_path):
    from hnrn_core.policies.hazard import HazardModel
    from hnrn_core.policies.hnrn import WEIGHTS_DIR
    from hnrn_core.policies.numpy_actor import NumpyActor
    from hnrn_core.training.ddpg_loop import TrainConfig, Trainer
    from hnrn_core.training.logs import CsvLog, read_csv
    from hnrn_core.training.prior import collect_prior_rows, fit_actor

    hmm = HazardModel.load(WEIGHTS_DIR / "hmm.npz")
    x, y = collect_prior_rows("turn-and-drive", hmm, ("ring-4",), episodes=2, seed=3, max_steps=60)
    assert x.shape[1] == 60 and y.shape == (len(x), 2) and np.all(np.abs(y) <= 1.0)
    agent = DDPG(60, 2, DDPGConfig(hidden=(32, 32)), seed=0)
    with torch.no_grad():
        before = float(((agent.actor(torch.as_tensor(x)) - torch.as_tensor(y)) ** 2).mean())
    assert fit_actor(agent.actor, x, y, updates=300, seed=0) < 0.5 * before

    calls = []
    cfg = TrainConfig(seed=0, updates=12, worlds=1, scenario_mix=("ring-4",), learning_starts=64, eval_every=0,
                      checkpoint_every=6, log_every=6, prior="turn-and-drive", prior_episodes=1, prior_updates=200,
                      critic_warmup=6, ddpg=DDPGConfig(batch_size=32, hidden=(16,), buffer_size=2000))
    trainer = Trainer(cfg, hmm, tmp_path, CsvLog(tmp_path / "train.csv"),
                      eval_fn=lambda actor: calls.append(actor) or {"success_rate": 1.0, "robot_success_rate": 1.0})
    res = trainer.run()
    assert res["prior_fit"]["rows"] > 0 and res["prior_fit"]["prior"] == "turn-and-drive"
    assert len(calls) == 1 and (tmp_path / "actor_best.npz").exists() and (tmp_path / "actor_prior.npz").exists()  # the imitated actor, evaluated at update 0
    assert read_csv(tmp_path / "train.csv")["update"][0] == 0.0
    imitated = NumpyActor.from_npz(tmp_path / "actor_best.npz").params
    again = Trainer(cfg, hmm, tmp_path, CsvLog(tmp_path / "train.csv", resume=True))
    assert again.resume() and again.prior_fit == trainer.prior_fit
    cfg.updates = 18
    again.run()
    assert len(calls) == 1  # no second imitation on resume
    assert set(imitated) == set(again.agent.actor_params())


def test_anchor_holds_the_actor_near_the_prior_and_survives_a_checkpoint(tmp_path):
    rng = np.random.default_rng(2)
    rows = rng.random((256, 6)).astype(np.float32)
    acts, rews = rng.uniform(-1, 1, (256, 2)), rng.random(256)
    drift = {}
    for w in (0.0, 50.0):
        agent = DDPG(6, 2, DDPGConfig(critic_lr=1e-3, actor_lr=3e-3, batch_size=32, hidden=(16,), anchor_weight=w), seed=0)
        agent.add(Transition(rows, acts, rews, rows, np.zeros(256), np.zeros(256)))
        start = agent.act(rows)
        agent.set_anchor()
        agent.update(300)
        drift[w] = float(np.abs(agent.act(rows) - start).mean())
    assert drift[50.0] < 0.25 * drift[0.0]
    agent.save(tmp_path / "ck.pt")
    back = DDPG.from_checkpoint(tmp_path / "ck.pt")
    x = torch.as_tensor(rows[:8])
    torch.testing.assert_close(back.anchor(x), agent.anchor(x))


def test_cli_prior_weight_without_a_prior_is_one_clear_error(tmp_path, capsys):
    from tools.cli import main

    rc = main(["train", "ddpg", "--prior", "none", "--prior-weight", "0.3", "--out", "none", "--run-dir", str(tmp_path / "run")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--prior-weight needs --prior" in err[0]
