"""`hnrn train ddpg --select`: which of a run's two actors is exported, and on what evidence."""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest

from hnrn_core.policies.hnrn import WEIGHTS_DIR
from hnrn_core.policies.numpy_actor import NumpyActor
from hnrn_core.training.selection import choose_export, selection_key

HMM = WEIGHTS_DIR / "hmm.npz"


def braking_actor() -> NumpyActor:
    """The shipped actor with its output layer answering 'full brake' whatever it sees: the robots
    come home later, or not at all, wherever the actor has a say in eq 9."""
    p = NumpyActor.from_npz(WEIGHTS_DIR / "actor.npz").params
    last = max(int(k[1:]) for k in p if k.startswith("w"))
    p[f"w{last}"] = np.zeros_like(p[f"w{last}"])
    p[f"b{last}"] = np.array([-20.0, 0.0], dtype=p[f"b{last}"].dtype)
    return NumpyActor.from_params(p)


def run_with(tmp_path, best: NumpyActor | None, final: NumpyActor):
    if best is not None:
        best.save_npz(tmp_path / "actor_best.npz")
    final.save_npz(tmp_path / "actor_final.npz")
    return tmp_path


def test_the_key_orders_success_then_robots_home_then_the_sooner_arrival():
    a = selection_key({"success_rate": 0.9, "robot_success_rate": 0.99, "time_spent_s": 30.0})
    b = selection_key({"success_rate": 0.9, "robot_success_rate": 0.99, "time_spent_s": 20.0})
    c = selection_key({"success_rate": 0.95, "robot_success_rate": 0.90, "time_spent_s": math.nan})
    assert b > a and c > b
    assert c[2] == -math.inf and b == (0.9, 0.99, -20.0)


@pytest.mark.parametrize("good_is", ["actor_best.npz", "actor_final.npz"])
def test_compare_exports_the_actor_the_deployed_policy_brings_home(tmp_path, good_is):
    good, bad = NumpyActor.from_npz(WEIGHTS_DIR / "actor.npz"), braking_actor()
    run = run_with(tmp_path, *((good, bad) if good_is == "actor_best.npz" else (bad, good)))
    choice = choose_export(run, "compare", "memory", HMM, "circle-2", episodes=2)
    assert choice.chosen == good_is
    other = ({"actor_best.npz", "actor_final.npz"} - {good_is}).pop()
    assert choice.keys[good_is][:2] == [1.0, 1.0] and tuple(choice.keys[good_is]) > tuple(choice.keys[other])
    rec = choice.record()
    assert rec["rule"] == "compare" and rec["episodes"] == 2 and rec["scenarios"] == "circle-2" and set(rec["keys"]) == {
        "actor_best.npz", "actor_final.npz"}


def test_a_tie_keeps_the_best_actor_and_the_other_rules_evaluate_nothing(tmp_path):
    good = NumpyActor.from_npz(WEIGHTS_DIR / "actor.npz")
    run = run_with(tmp_path, good, good)  # the same bytes: nothing to compare
    assert choose_export(run, "compare", "memory", HMM, "circle-2").record() == {"rule": "compare", "chosen": "actor_best.npz"}
    run = run_with(tmp_path, braking_actor(), good)
    assert choose_export(run, "best", "memory", HMM, "circle-2").chosen == "actor_best.npz"
    assert choose_export(run, "final", "memory", HMM, "circle-2").chosen == "actor_final.npz"
    tie = tmp_path / "tie"
    tie.mkdir()
    shutil.copy(WEIGHTS_DIR / "actor.npz", tie / "actor_best.npz")
    np.savez(tie / "actor_final.npz", **good.params, note=np.array([1]))  # other bytes, the same actor
    choice = choose_export(tie, "compare", "memory", HMM, "circle-2", episodes=1)
    assert choice.keys["actor_best.npz"] == choice.keys["actor_final.npz"] and choice.chosen == "actor_best.npz"


def test_a_run_without_a_best_actor_exports_its_last(tmp_path):
    run = run_with(tmp_path, None, braking_actor())
    assert choose_export(run, "compare", "memory", HMM, "circle-2").chosen == "actor_final.npz"
