"""`hnrn evaluate --lambda-study`: the intervals exactly, and a tiny run through the command line."""

from __future__ import annotations

import json
import math

import pytest

from tools.lambda_study import mean_interval, wilson


def test_wilson_interval_known_values():
    lo, hi = wilson(8, 10)
    assert lo == pytest.approx(0.4902, abs=1e-4) and hi == pytest.approx(0.9433, abs=1e-4)
    assert wilson(10, 10)[1] == pytest.approx(1.0) and wilson(0, 10)[0] == pytest.approx(0.0, abs=1e-12)
    assert all(math.isnan(v) for v in wilson(0, 0))


def test_mean_interval_is_196_standard_errors():
    lo, hi = mean_interval(10.0, 2.0, 16)
    assert (lo, hi) == pytest.approx((10.0 - 1.959963984540054 * 0.5, 10.0 + 1.959963984540054 * 0.5))
    assert all(math.isnan(v) for v in mean_interval(10.0, 2.0, 1))


@pytest.mark.slow
def test_lambda_study_runs_hmm_and_fixed_on_the_same_seeds(capsys):
    from tools.cli import main

    rc = main(["evaluate", "--lambda-study", "--scenarios", "circle-2", "--lambda-modes", "hmm,3", "--episodes", "2",
               "--seed", "7", "--workers", "1", "--json"])
    assert rc == 0
    rows = json.loads(capsys.readouterr().out)
    assert [(r["lambda"], r["scenario"], r["episodes"], r["seed"]) for r in rows] == [("hmm", "circle-2", 2, 7), ("3", "circle-2", 2, 7)]
    for r in rows:
        lo, hi = r["success_ci95"]
        assert lo <= r["success_rate"] <= hi


def test_lambda_study_refuses_a_lambda_outside_the_hmm_range(capsys):
    from tools.cli import main

    assert main(["evaluate", "--lambda-study", "--lambda-modes", "hmm,12"]) == 2
    assert "outside the HMM's range" in capsys.readouterr().err
