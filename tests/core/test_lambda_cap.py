"""The cap on the HMM's lambda_s: `--lambda-max` clips the paper's hazard and nothing else; the
shipped hnrn runs uncapped, the scan-only and scripted avoidances with their caps."""

import numpy as np
import pytest

from hnrn_core.errors import UserError
from hnrn_core.policies.base import Observation
from hnrn_core.policies.hnrn import LAMBDA_MAX, HNRNPolicy
from hnrn_core.policies.registry import make_policy


def test_the_cap_clips_the_hmm_lambda_and_nothing_else():
    rng = np.random.default_rng(0)
    capped, paper = make_policy("hnrn", lambda_max=LAMBDA_MAX), make_policy("hnrn-paper")
    capped.reset(8)
    paper.reset(8)
    raw_seen = []
    for _ in range(40):  # from open to cluttered scans, so the filter visits high ranks
        scan = rng.uniform(0.15, 3.5, (8, 360)) * rng.uniform(0.05, 1.0, (8, 1))
        scan[rng.random(8) < 0.3] = 3.5  # open space too: the low ranks under the cap
        obs = Observation(scan=scan, pose=rng.uniform(-5, 5, (8, 3)), velocity=np.zeros((8, 2)),
                          goal=rng.uniform(-5, 5, (8, 2)), radius=np.full(8, 0.225), active=np.ones(8, bool))
        raw = paper._hazard(obs)
        np.testing.assert_array_equal(capped._hazard(obs), np.minimum(raw, LAMBDA_MAX))
        raw_seen.append(raw)
    raw_seen = np.concatenate(raw_seen)
    assert raw_seen.max() > LAMBDA_MAX and raw_seen.min() < LAMBDA_MAX  # the cap was exercised both ways


def test_hnrn_and_hnrn_plus_have_their_own_caps():
    from hnrn_core.policies.hnrn import PLUS_LAMBDA_MAX

    assert make_policy("hnrn").lambda_max is None and LAMBDA_MAX == 5.0
    assert make_policy("hnrn", lambda_max=5.0).lambda_max == 5.0
    assert make_policy("hnrn-scripted").lambda_max == PLUS_LAMBDA_MAX
    assert make_policy("hnrn-scripted", lambda_max=10.0, guard=False).guard is None
    assert make_policy("hnrn-plus").lambda_max == PLUS_LAMBDA_MAX == 6.0
    assert make_policy("hnrn-plus", lambda_max=8.0).lambda_max == 8.0
    assert make_policy("hnrn-paper").lambda_max is None


@pytest.mark.parametrize("bad", [0.5, -1.0, float("nan")])
def test_a_cap_below_one_is_refused(bad):
    with pytest.raises(UserError, match="lambda_max"):
        HNRNPolicy(actor=None, hazard_model=None, lambda_mode="fixed", fixed_lambda=5, lambda_max=bad)
