"""The shipped actor's recipe end to end on a tiny budget: DAgger prior, then DDPG in the fused loop."""

from __future__ import annotations

import numpy as np
import pytest

from hnrn_core.policies.actor_memory import MEMORY_DIM
from hnrn_core.policies.hazard import HazardModel
from hnrn_core.policies.hnrn import WEIGHTS_DIR
from hnrn_core.policies.numpy_actor import NumpyActor


@pytest.mark.slow
def test_memory_recipe_distils_then_trains_ddpg_rows_of_the_memory_input(tmp_path):
    import torch

    from hnrn_core.training.ddpg_loop import Trainer, TrainConfig
    from hnrn_core.training.periodic_eval import make_eval_fn

    torch.set_num_threads(1)
    hmm = HazardModel.load(WEIGHTS_DIR / "hmm.npz")
    cfg = TrainConfig(seed=0, updates=30, worlds=1, scenario_mix=("ring-2",), learning_starts=64, variant="memory",
                      prior="orca", prior_rounds=1, prior_episodes=1, prior_updates=20, eval_every=15,
                      eval_episodes=1, eval_scenario="circle-2", checkpoint_every=0)
    trainer = Trainer(cfg, hmm, tmp_path, eval_fn=make_eval_fn(hmm, "circle-2", 1, variant="memory"))
    out = trainer.run()
    assert out["updates"] == 30
    assert out["prior_fit"]["prior"] == "orca" and out["prior_fit"]["rows"] > 0
    assert trainer.agent.obs_dim == MEMORY_DIM and trainer.agent.anchor is not None
    b = trainer.agent.buffer
    rows = b.obs[: len(b)]
    # the rows are memory inputs: lambda_s / 10 in the last column, within the capped 1..5
    assert rows.shape[1] == MEMORY_DIM and np.all((rows[:, -1] >= 0.1 - 1e-6) & (rows[:, -1] <= 0.5 + 1e-6))
    # the update-0 evaluation of the distilled actor and the later ones are on the curve
    assert [r["update"] for r in trainer.history if np.isfinite(r["eval_success_rate"])][0] == 0
    assert NumpyActor.from_npz(tmp_path / "actor_best.npz").input_dim == MEMORY_DIM


def test_memory_eval_runs_the_deployed_policy_without_recovery(monkeypatch):
    import hnrn_core.training.periodic_eval as co
    from hnrn_core.policies.hnrn import LAMBDA_MAX

    seen = []
    monkeypatch.setattr(co, "evaluation_summary", lambda pol, *a: seen.append(pol) or {})
    hmm = HazardModel.load(WEIGHTS_DIR / "hmm.npz")
    rng = np.random.default_rng(0)
    actor = NumpyActor({"w0": rng.standard_normal((4, MEMORY_DIM)).astype(np.float32), "b0": np.zeros(4, np.float32),
                        "w1": rng.standard_normal((2, 4)).astype(np.float32), "b1": np.zeros(2, np.float32)})
    co.make_eval_fn(hmm, "circle-2", 1, variant="memory", with_additions=True)(actor)
    (pol,) = seen
    assert pol.recovery is None and pol.approach is not None and pol.guard is not None
    assert pol.lambda_max == LAMBDA_MAX and pol.memory
