"""`hnrn evaluate`: the JSON keys of the navigation metrics, seeds S, S+1, ..., and clean user errors."""

import json

import pytest

from hnrn_core.errors import UserError
from tools import cli
from tools.evaluate import evaluate_method

KEYS = {"success_rate", "collision_rate", "timeout_rate", "time_spent_s", "path_length_m", "extra_time_s",
        "episodes", "robot_success_rate"}


def test_evaluate_method_keys_and_seeds():
    res = evaluate_method("target", "random-6", episodes=2, seed=3)
    assert KEYS <= set(res) and {k + "_std" for k in KEYS - {"episodes"}} <= set(res)
    assert res["episodes"] == 2 and res["method"] == "target" and res["scenario"] == "random-6"
    head_on = evaluate_method("target", "circle-2", episodes=1, seed=0)
    assert head_on["collision_rate"] == 1.0  # the target controller alone drives into the oncoming robot
    # episode e uses seed S + e: the first episode of a run from seed 4 is the second of the run from 3
    first = evaluate_method("target", "random-6", episodes=1, seed=3)
    second = evaluate_method("target", "random-6", episodes=1, seed=4)
    for k in ("robot_success_rate", "collision_rate"):
        assert res[k] == pytest.approx((first[k] + second[k]) / 2)


def test_cli_json(capsys):
    assert cli.main(["evaluate", "--method", "target", "--scenario", "random-4", "--episodes", "2", "--seed", "0", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert KEYS <= set(res) and res["episodes"] == 2


def test_cli_table_and_errors(capsys):
    assert cli.main(["evaluate", "--method", "target", "--scenario", "circle-2", "--episodes", "1"]) == 0
    out = capsys.readouterr().out
    assert "success_rate" in out and "collision_rate" in out
    assert cli.main(["evaluate", "--method", "nope", "--scenario", "circle-2", "--episodes", "1"]) == 2
    with pytest.raises(UserError, match="scenario"):
        evaluate_method("target", "square-3", 1, 0)


def _cli_json(capsys, *argv) -> dict:
    assert cli.main(["evaluate", *argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_cli_switches_each_hnrn_addition_off(capsys, tmp_path):
    """--no-recovery --no-guard --lambda-max 10 --no-approach is the paper's hierarchy: with the
    paper's scan-only actor it is hnrn-paper; on random-5 seed 7 the additions change the episode."""
    import shutil

    from hnrn_core.policies.hnrn import WEIGHTS_DIR

    shutil.copy(WEIGHTS_DIR / "actor_paper.npz", tmp_path / "actor.npz")
    shutil.copy(WEIGHTS_DIR / "hmm.npz", tmp_path / "hmm.npz")
    common = ["--scenario", "random-5", "--episodes", "1", "--seed", "7"]
    paper = _cli_json(capsys, "--method", "hnrn-paper", *common)
    off = _cli_json(capsys, "--method", "hnrn", "--no-recovery", "--no-guard", "--lambda-max", "10", "--no-approach",
                    "--weights-dir", str(tmp_path), *common)
    shipped = _cli_json(capsys, "--method", "hnrn", "--weights-dir", str(tmp_path), *common)
    off["options"].pop("weights_dir")
    assert off["options"] == {"recovery": False, "guard": False, "lambda_max": 10.0, "approach": False}
    keys = ("success_rate", "robot_success_rate", "collision_rate", "path_length_m", "time_spent_s")
    assert [off[k] for k in keys] == [paper[k] for k in keys]
    assert [shipped[k] for k in keys] != [paper[k] for k in keys]
