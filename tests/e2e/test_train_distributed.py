"""One recipe, two samplers: with the same seed, the trainer fed by agent processes over Zenoh
(one world service in lockstep, paced by the trainer) makes the same rows and the same actor as
the trainer stepping the world in-process; with a trainer slower than its fleet, the world never
runs more than its lead ahead of the steps the trainer took."""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = pytest.mark.slow

K = 20
"""DDPG updates compared."""


def _config(updates: int = K):
    from hnrn_core.training.ddpg_loop import TrainConfig
    from hnrn_core.training.ddpg import DDPGConfig

    # No actor push to the behaviour (sync_every) and no evaluation (so no publication): both
    # paths act with the initial actor throughout, so the rows depend on the seed alone.
    return TrainConfig(seed=3, updates=updates, max_wall_s=300, worlds=1, episode_steps=30, world_steps=30,
                       scenario_mix=("circle-4",), variant="memory", noise=0.3, noise_final=0.3, noise_correlation=0.9,
                       learning_starts=200, updates_per_step=1, sync_every=10**9, eval_every=0, checkpoint_every=0,
                       ddpg=DDPGConfig(critic_lr=1e-3, tau=0.01, batch_size=64, hidden=(32, 32)))


def _both(tmp_path, updates: int, update_delay_s: float = 0.0, **fleet_options):
    """(in-process trainer, fleet trainer, the fleet's stats) of one config; `update_delay_s`
    makes each of the fleet trainer's updates that much slower than its fleet."""
    import torch

    from deploy.train_distributed import fleet_sampler
    from hnrn_core.policies.hazard import HazardModel
    from hnrn_core.policies.hnrn import WEIGHTS_DIR
    from hnrn_core.training.ddpg_loop import Trainer

    torch.set_num_threads(1)
    hmm = WEIGHTS_DIR / "hmm.npz"
    hazard = HazardModel.load(hmm)
    local = Trainer(_config(updates), hazard, tmp_path / "local")
    local.run()
    cfg = _config(updates)
    fleet = Trainer(cfg, hazard, tmp_path / "fleet",
                    sampler=fleet_sampler(cfg, tmp_path / "fleet", hmm, worlds=1, **fleet_options))
    if update_delay_s:
        import time

        update = fleet.agent.update

        def slow_update(*args, **kw):
            time.sleep(update_delay_s)  # a learner on a slower machine
            return update(*args, **kw)

        fleet.agent.update = slow_update
    out = fleet.run()
    assert local.agent.updates == fleet.agent.updates == updates
    return local, fleet, out["fleet"]


def _same_rows_and_actor(local, fleet) -> None:
    # the same rows, in the same order (robots in index order, step after step)
    a, b = local.agent.buffer, fleet.agent.buffer
    n = min(a.size, b.size)
    assert n >= 200
    for col in ("obs", "action", "reward", "next_obs", "terminated", "truncated"):
        np.testing.assert_allclose(getattr(b, col)[:n], getattr(a, col)[:n], atol=1e-6, err_msg=col)
    pa, pb = local.agent.actor_params(), fleet.agent.actor_params()
    assert max(float(np.max(np.abs(pa[k] - pb[k]))) for k in pa) < 1e-6


def test_fleet_and_in_process_give_the_same_actor(tmp_path):
    local, fleet, stats = _both(tmp_path, K)
    assert stats["late_rows"] == 0 and stats["rejected"] == 0 and stats["catch_up_steps"] == 0, stats
    _same_rows_and_actor(local, fleet)


def test_a_paced_fleet_never_runs_ahead_of_a_slow_trainer_and_gives_the_same_rows(tmp_path):
    from services.pacing import MIN_LEAD_STEPS

    # 60 updates of 50 ms more each: unpaced, the world would run ~100 steps ahead meanwhile
    local, fleet, stats = _both(tmp_path, 60, update_delay_s=0.05, max_lead_steps=MIN_LEAD_STEPS)
    pacing = stats["pacing"]["w0"]
    assert stats["max_lead_steps"] == pacing["max_lead_steps"] == MIN_LEAD_STEPS
    # the world's own record, and what the trainer saw: no row more than the lead ahead of the
    # last step handed to the trainer
    assert pacing["lead_max"] <= MIN_LEAD_STEPS and stats["lead_max"]["w0"] <= MIN_LEAD_STEPS, stats
    assert pacing["paced_ticks"] > 10 and stats["paced_share"] > 0, stats
    assert stats["late_rows"] == 0 and stats["catch_up_steps"] == 0, stats
    _same_rows_and_actor(local, fleet)


def test_a_fleets_learner_with_a_world_of_its_own_learns_from_both(tmp_path):
    import torch

    from deploy.train_distributed import fleet_sampler
    from hnrn_core.policies.hazard import HazardModel
    from hnrn_core.policies.hnrn import WEIGHTS_DIR
    from hnrn_core.training.ddpg_loop import Trainer

    torch.set_num_threads(1)
    hmm = WEIGHTS_DIR / "hmm.npz"
    cfg = _config(K)
    trainer = Trainer(cfg, HazardModel.load(hmm), tmp_path,
                      sampler=fleet_sampler(cfg, tmp_path, hmm, worlds=1, learner_worlds=1))
    stats = trainer.run()["fleet"]
    own = stats["learner_worlds"]
    assert trainer.agent.updates == K and own["worlds"] == 1
    # both sources gave rows, every row the buffer holds came from one of them
    assert stats["rows"] > 0 and own["rows"] > 0, stats
    assert trainer.agent.buffer.added == stats["rows"] + own["rows"]
