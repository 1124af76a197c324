"""One recipe, two samplers: with the same seed, the trainer fed by agent processes over Zenoh
(one world service in lockstep) makes the same rows and the same actor as the trainer stepping
the world in-process."""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = pytest.mark.slow

K = 20
"""DDPG updates compared."""


def _config():
    from hnrn_core.training.ddpg_loop import TrainConfig
    from hnrn_core.training.ddpg import DDPGConfig

    # No actor push to the behaviour (sync_every) and no evaluation (so no publication): both
    # paths act with the initial actor throughout, so the rows depend on the seed alone.
    return TrainConfig(seed=3, updates=K, max_wall_s=300, worlds=1, episode_steps=30, world_steps=30,
                       scenario_mix=("circle-4",), variant="memory", noise=0.3, noise_final=0.3, noise_correlation=0.9,
                       learning_starts=200, updates_per_step=1, sync_every=10**9, eval_every=0, checkpoint_every=0,
                       ddpg=DDPGConfig(critic_lr=1e-3, tau=0.01, batch_size=64, hidden=(32, 32)))


def test_fleet_and_in_process_give_the_same_actor(tmp_path):
    import torch

    from deploy.train_distributed import fleet_sampler
    from hnrn_core.policies.hazard import HazardModel
    from hnrn_core.policies.hnrn import WEIGHTS_DIR
    from hnrn_core.training.ddpg_loop import Trainer

    torch.set_num_threads(1)
    hmm = WEIGHTS_DIR / "hmm.npz"
    hazard = HazardModel.load(hmm)
    local = Trainer(_config(), hazard, tmp_path / "local")
    local.run()
    cfg = _config()
    fleet = Trainer(cfg, hazard, tmp_path / "fleet", sampler=fleet_sampler(cfg, tmp_path / "fleet", hmm, worlds=1))
    out = fleet.run()

    assert local.agent.updates == fleet.agent.updates == K
    stats = out["fleet"]
    assert stats["late_rows"] == 0 and stats["rejected"] == 0 and stats["catch_up_steps"] == 0, stats
    # the same rows, in the same order (robots in index order, step after step)
    a, b = local.agent.buffer, fleet.agent.buffer
    n = min(a.size, b.size)
    assert n >= 200
    for col in ("obs", "action", "reward", "next_obs", "terminated", "truncated"):
        np.testing.assert_allclose(getattr(b, col)[:n], getattr(a, col)[:n], atol=1e-6, err_msg=col)
    pa, pb = local.agent.actor_params(), fleet.agent.actor_params()
    assert max(float(np.max(np.abs(pa[k] - pb[k]))) for k in pa) < 1e-6
