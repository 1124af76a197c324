"""DDPG: updates change the actor; terminated rows do not bootstrap, truncated rows do;
a checkpoint restores the exact state (an update after resume equals one without the break)."""

from dataclasses import replace

import numpy as np
import pytest
import torch

from hnrn_core.errors import UserError
from hnrn_core.training.ddpg import DDPG, DDPGConfig, td_target
from hnrn_core.training.replay import ReplayBuffer
from hnrn_core.training.transitions import Transition
from hnrn_core.training.rewards import COLLISION_PENALTY, collision_reward, coverage_reward


def test_td_target_bootstraps_on_truncation_not_on_termination():
    r = torch.tensor([1.0, 1.0])
    term = torch.tensor([1.0, 0.0])  # row 0 collided, row 1 truncated by the cap
    q = torch.tensor([5.0, 5.0])
    np.testing.assert_allclose(td_target(r, term, q, 0.99).numpy(), [1.0, 1.0 + 0.99 * 5.0], rtol=1e-6)


def fill(agent, terminated: float, truncated: float, n=256):
    rng = np.random.default_rng(0)
    obs = rng.random((n, agent.obs_dim)).astype(np.float32)
    agent.add(Transition(obs, rng.uniform(-1, 1, (n, 2)), np.ones(n), obs, np.full(n, terminated), np.full(n, truncated)))
    return obs


def test_update_changes_actor_and_keeps_terminated_apart_from_truncated():
    cfg = DDPGConfig(critic_lr=3e-3, actor_lr=1e-3, tau=0.05, gamma=0.9, batch_size=32, hidden=(16, 16), buffer_size=1000)
    q = {}
    for kind, (term, trunc) in {"terminated": (1.0, 0.0), "truncated": (0.0, 1.0)}.items():
        agent = DDPG(8, 2, cfg, seed=0)
        with pytest.raises(UserError):
            agent.update(1)
        obs = fill(agent, term, trunc)
        before = agent.act(obs)
        losses = agent.update(250)
        assert set(losses) == {"actor_loss", "critic_loss"} and agent.updates == 250
        assert np.abs(agent.act(obs) - before).max() > 1e-3
        with torch.no_grad():
            q[kind] = float(agent.critic(torch.as_tensor(obs), torch.as_tensor(agent.act(obs))).mean())
        assert agent.buffer.truncated.sum() == 256 * trunc and agent.buffer.terminated.sum() == 256 * term
    # reward 1 per step: Q -> 1 without bootstrap, towards 1 / (1 - 0.9) = 10 with it
    assert q["terminated"] == pytest.approx(1.0, abs=0.3)
    assert q["truncated"] > 2.0


def test_checkpoint_round_trip(tmp_path):
    cfg = DDPGConfig(batch_size=32, hidden=(16,), buffer_size=500)
    a = DDPG(6, 2, cfg, seed=1)
    fill(a, 0.0, 1.0, n=100)
    a.update(5)
    a.save(tmp_path / "ck.pt", {"steps": 7})
    b = DDPG(6, 2, cfg, seed=99)
    assert b.load(tmp_path / "ck.pt") == {"steps": 7}
    assert b.updates == 5 and b.buffer.added == 100
    for k, v in a.actor_params().items():
        np.testing.assert_array_equal(b.actor_params()[k], v)
    # same buffer rows + restored nets, optimizers and sampler -> the same next update
    fill(b, 0.0, 1.0, n=100)
    b.buffer.added = a.buffer.added
    la, lb = a.update(3), b.update(3)
    assert la == pytest.approx(lb, rel=1e-6)
    for k, v in a.actor_params().items():
        np.testing.assert_allclose(b.actor_params()[k], v, atol=1e-7)
    c = DDPG.from_checkpoint(tmp_path / "ck.pt")
    assert c.updates == 5


def test_replay_ring_wraps_and_rejects_nan():
    buf = ReplayBuffer(3, 2, capacity=5)
    for i in range(3):
        buf.add(Transition(np.full((2, 3), i), np.zeros((2, 2)), np.full(2, i), np.zeros((2, 3)), [0, 1], [1, 0]))
    assert len(buf) == 5 and buf.added == 6 and buf.pos == 1
    assert buf.reward.tolist() == [2, 0, 1, 1, 2]
    with pytest.raises(ValueError, match="reward"):
        buf.add(Transition(np.zeros((1, 3)), np.zeros((1, 2)), [np.nan], np.zeros((1, 3)), [0], [0]))


def test_rewards_eq5_normalized_plus_penalty():
    scan = np.full((2, 4), 3.5)
    scan[1] = [0.0, 3.5, 1.75, 3.5]
    np.testing.assert_allclose(coverage_reward(scan, 3.5), [0.0, -(3.5 + 1.75) / 14])
    np.testing.assert_allclose(collision_reward(scan, [True, False], 3.5), [COLLISION_PENALTY, -(3.5 + 1.75) / 14])


def test_trainer_runs_and_resumes(tmp_path):
    from hnrn_core.training.ddpg_loop import TrainConfig, Trainer
    from hnrn_core.training.training_scenarios import training_scenario
    from hnrn_core.training.logs import CsvLog, read_csv

    for name in ("ring-6", "dense-8"):
        sc = training_scenario(name, 3)
        assert sc.n_robots == int(name.split("-")[1]) and np.all(np.abs(sc.starts) < 6) and np.all(np.abs(sc.goals) < 6)
    cfg = TrainConfig(seed=0, updates=20, worlds=2, scenario_mix=("random-4", "ring-4"), behaviour="actor",
                      learning_starts=128, eval_every=0, checkpoint_every=10, log_every=10,
                      ddpg=DDPGConfig(batch_size=32, hidden=(16,), buffer_size=2000))
    first = Trainer(cfg, None, tmp_path, CsvLog(tmp_path / "train.csv"))
    res = first.run()
    assert res["updates"] == 20 and (tmp_path / "checkpoint.pt").exists() and (tmp_path / "actor_final.npz").exists()
    cfg.updates = 30
    again = Trainer(cfg, None, tmp_path, CsvLog(tmp_path / "train.csv", resume=True))
    assert again.resume() and again.agent.updates == 20 and again.steps == first.steps
    for k, v in first.agent.actor_params().items():
        np.testing.assert_array_equal(again.agent.actor_params()[k], v)
    assert again.run()["updates"] == 30
    log = read_csv(tmp_path / "train.csv")
    assert log["update"] == [10.0, 20.0, 30.0]
    assert set(log) >= {"update", "wall_s", "actor_loss", "critic_loss", "reward", "eval_success_rate"}


def test_near_field_coverage_clips_at_the_range():
    scan = np.full((1, 4), 3.5)
    scan[0, 0] = 0.75
    scan[0, 1] = 2.0  # beyond 1.5 m: open for the near-field view
    np.testing.assert_allclose(coverage_reward(scan, 3.5, 1.5), [(0.75 - 1.5) / (4 * 1.5)])
    np.testing.assert_allclose(coverage_reward(scan, 3.5), [((0.75 - 3.5) + (2.0 - 3.5)) / (4 * 3.5)])
    assert collision_reward(scan, np.array([True]), 3.5, 1.5)[0] == pytest.approx(-0.125 + COLLISION_PENALTY)


def test_asymmetric_critic_sees_extra_columns_the_actor_never_does(tmp_path):
    cfg = DDPGConfig(critic_lr=3e-3, actor_lr=1e-3, batch_size=32, hidden=(16, 16), buffer_size=1000)
    agent = DDPG(6, 2, cfg, seed=0, critic_extra=3)
    rng = np.random.default_rng(1)
    rows = rng.random((256, 9)).astype(np.float32)
    agent.add(Transition(rows, rng.uniform(-1, 1, (256, 2)), rng.random(256), rows, np.zeros(256), np.zeros(256)))
    agent.update(5)
    assert agent.actor.net[0].in_features == 6 and agent.critic.net[0].in_features == 9 + 2
    a = torch.zeros(4, 2)
    x = torch.as_tensor(rows[:4])
    y = x.clone()
    y[:, 6:] += 1.0  # only the critic-only columns differ
    assert not torch.allclose(agent.critic(x, a), agent.critic(y, a))
    agent.save(tmp_path / "ck.pt")
    back = DDPG.from_checkpoint(tmp_path / "ck.pt")
    assert back.critic_extra == 3
    torch.testing.assert_close(back.critic(x, a), agent.critic(x, a))
    with pytest.raises(UserError, match="critic_extra"):
        DDPG(6, 2, cfg).load(tmp_path / "ck.pt")


def test_eval_scenarios_are_checked_up_front():
    from hnrn_core.training.training_scenarios import parse_eval_scenarios

    assert parse_eval_scenarios(" circle-8, random-20 ") == "circle-8,random-20"
    with pytest.raises(UserError, match="bogus-3"):
        parse_eval_scenarios("circle-8,bogus-3")
    with pytest.raises(UserError, match="empty"):
        parse_eval_scenarios(" , ")


def test_eval_fn_runs_the_paper_hierarchy_or_the_deployed_policy(monkeypatch):
    """--eval-additions: the periodic evaluation (and so the best-actor choice) runs the policy
    that will be deployed, with the stall recovery, speed guard and lambda_s cap."""
    import hnrn_core.training.periodic_eval as co
    from hnrn_core.policies.hazard import HazardModel
    from hnrn_core.policies.hnrn import LAMBDA_MAX, PLUS_LAMBDA_MAX, WEIGHTS_DIR
    from hnrn_core.policies.numpy_actor import NumpyActor

    seen = []
    monkeypatch.setattr(co, "evaluation_summary", lambda pol, *a: seen.append(pol) or {})
    hmm = HazardModel.load(WEIGHTS_DIR / "hmm.npz")
    actor = NumpyActor.from_npz(WEIGHTS_DIR / "actor_paper.npz")
    co.make_eval_fn(hmm, "circle-2", 1)(actor)
    co.make_eval_fn(hmm, "circle-2", 1, with_additions=True)(actor)
    bare, deployed = seen
    assert bare.recovery is None and bare.guard is None and bare.lambda_max is None
    assert deployed.recovery is not None and deployed.guard is not None and not deployed.guard.side
    assert deployed.lambda_max == LAMBDA_MAX
    plus = NumpyActor.from_npz(WEIGHTS_DIR / "actor_plus.npz")
    co.make_eval_fn(hmm, "circle-2", 1, variant="plus", with_additions=True)(plus)
    assert seen[-1].lambda_max == PLUS_LAMBDA_MAX and seen[-1].guard.side


def test_an_interrupted_run_keeps_its_checkpoint_and_final_actor(tmp_path, monkeypatch):
    from hnrn_core.training.ddpg_loop import TrainConfig, Trainer
    from hnrn_core.training.logs import CsvLog

    cfg = TrainConfig(seed=0, updates=1000, worlds=1, scenario_mix=("random-4",), behaviour="actor",
                      learning_starts=64, eval_every=0, checkpoint_every=0, log_every=10,
                      ddpg=DDPGConfig(batch_size=32, hidden=(16,), buffer_size=2000))
    trainer = Trainer(cfg, None, tmp_path, CsvLog(tmp_path / "train.csv"))
    step = trainer.step_worlds

    def interrupted_after_some_updates():
        if trainer.agent.updates >= 6:
            raise KeyboardInterrupt
        return step()

    monkeypatch.setattr(trainer, "step_worlds", interrupted_after_some_updates)
    with pytest.raises(KeyboardInterrupt):
        trainer.run()
    assert (tmp_path / "checkpoint.pt").exists() and (tmp_path / "actor_final.npz").exists()
    again = Trainer(cfg, None, tmp_path, CsvLog(tmp_path / "train.csv", resume=True))
    assert again.resume() and again.agent.updates == trainer.agent.updates >= 6


def test_an_update_anchor_weight_replaces_the_configured_one_for_those_steps():
    def trained(config_weight: float, override: float | None):
        cfg = DDPGConfig(batch_size=32, hidden=(16, 16), buffer_size=1000, anchor_weight=config_weight)
        agent = DDPG(8, 2, cfg, seed=0)
        fill(agent, 0.0, 1.0)
        agent.set_anchor()
        agent.update(30, anchor_weight=override)
        return agent.actor_params()

    strong, overridden, weak = trained(5.0, None), trained(1.0, 5.0), trained(1.0, None)
    for k in strong:
        np.testing.assert_array_equal(overridden[k], strong[k])
    assert max(float(np.abs(weak[k] - strong[k]).max()) for k in strong) > 1e-6  # the weight matters


def test_the_anchor_holds_tighter_only_while_the_robots_actor_lags(tmp_path):
    from hnrn_core.training.ddpg_loop import TrainConfig, Trainer

    cfg = TrainConfig(seed=0, updates=60, worlds=1, scenario_mix=("ring-4",), behaviour="actor", learning_starts=64,
                      updates_per_step=2, sync_every=5, stale_after=100, stale_anchor_weight=2.0, eval_every=0,
                      checkpoint_every=0, ddpg=DDPGConfig(batch_size=32, hidden=(16,), buffer_size=2000, anchor_weight=0.5))
    t = Trainer(cfg, None, tmp_path)
    t.sampler.behaviour_updates, t.agent.updates = 0, 100
    assert t.anchor_weight() == 0.5  # at the limit: not yet stale
    t.agent.updates = 101
    assert t.anchor_weight() == 2.0
    # the stale weight is a floor: a stronger configured anchor stays, and a run without one keeps none
    for configured, stale in ((3.0, 3.0), (0.0, 0.0)):
        t.cfg = replace(cfg, ddpg=replace(cfg.ddpg, anchor_weight=configured))
        assert t.anchor_weight() == stale
    t.cfg = cfg
    # in-process the robots get the trainer's actor every sync_every steps: it never lags that far
    t.agent.updates = 0
    lags, update = [], t.agent.update

    def recording(*args, **kw):
        lags.append((t.agent.updates - t.sampler.behaviour_updates, kw["anchor_weight"]))
        return update(*args, **kw)

    t.agent.update = recording
    t.run()
    assert lags and max(lag for lag, _ in lags) <= cfg.sync_every * cfg.updates_per_step
    assert {w for _, w in lags} == {0.5}
