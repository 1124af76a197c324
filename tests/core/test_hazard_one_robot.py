"""The hazard filter's one-robot form (what an agent process runs every step) against the
general form: bit for bit at N = 1 (posterior and lambda_s, both modes, first step, inactive
steps, the log-space fallback), and against a batch of robots: the same rank, the expected
rank and posterior to 1e-12 (a (1, .) BLAS product rounds differently from a row of an
(N, .) one, in the general form as in this one), and hmmlearn's forward pass to 1e-9."""

import numpy as np
import pytest
from hmmlearn.hmm import GaussianHMM  # noqa: F401  (to_gaussian_hmm builds one)
from hypothesis import example, given, settings
from hypothesis import strategies as st

from hnrn_core.policies.hazard import HazardFilter, HazardModel
from hnrn_core.training.hmm_fit import to_gaussian_hmm


def model(seed: int, k: int = 10, f: int = 36, sparse: bool = False) -> HazardModel:
    """A random ranked HMM; `sparse` puts zeros in the transitions and the start, so that a
    scan far from the means can underflow every state (the log-space fallback)."""
    rng = np.random.default_rng(seed)
    tm = rng.random((k, k)) + np.eye(k) * 5
    sp = rng.random(k)
    if sparse:
        tm[rng.random((k, k)) < 0.5] = 0.0
        np.fill_diagonal(tm, 1.0)
        sp[: k // 2] = 0.0
    tm /= tm.sum(1, keepdims=True)
    return HazardModel(startprob=sp / sp.sum(), transmat=tm, means=rng.random((k, f)),
                       covars=rng.uniform(0.002, 0.05, (k, f)), rank=rng.permutation(k) + 1,
                       state_reward=np.zeros(k), version="test")


def sequence(seed: int, steps: int, n: int, far: bool, f: int = 36):
    """Features as an agent's (float32-rounded, in [0, 1]; `far`: some steps far outside, up to
    40, so emissions differ by thousands in log space) and an active mask with inactive steps."""
    rng = np.random.default_rng(seed)
    x = rng.random((steps, n, f)).astype(np.float32).astype(np.float64)
    if far:
        x[rng.random(steps) < 0.3] *= 40.0
    active = rng.random((steps, n)) < 0.8
    return x, active


@settings(max_examples=150, deadline=None)
@given(seed=st.integers(0, 10_000), steps=st.integers(1, 25), mode=st.sampled_from(["rank", "expected"]),
       sparse=st.booleans(), far=st.booleans(), masks=st.sampled_from(["none", "array", "mixed"]))
def test_one_robot_form_is_the_general_form_bit_for_bit(seed, steps, mode, sparse, far, masks):
    hm = model(seed, sparse=sparse)
    x, active = sequence(seed + 1, steps, 1, far)
    fast, ref = HazardFilter(hm, 1, mode), HazardFilter(hm, 1, mode)
    for t in range(steps):
        a = None if masks == "none" or (masks == "mixed" and t % 2) else active[t]
        h_fast = fast.update(x[t], a)
        h_ref = ref._update_rows(x[t], a)
        assert h_fast.tobytes() == h_ref.tobytes()
        assert fast.posterior.tobytes() == ref.posterior.tobytes()
        assert fast.started.tolist() == ref.started.tolist()
    fast.reset()
    assert fast.started.tolist() == [False] and fast.update(x[0]).tobytes() == HazardFilter(hm, 1, mode)._update_rows(x[0]).tobytes()


def test_the_log_space_fallback_runs_and_agrees():
    """A case that underflows every state in linear space: the start puts all mass on state 0,
    and the scan is far from state 0's mean and near another's."""
    hm = model(5, sparse=True)
    start = np.zeros(hm.n_states)
    start[0] = 1.0
    hm.startprob = start
    x = (hm.means[1] + 30.0)[None, :]
    le = HazardFilter(hm, 1)._c + np.concatenate([x, x * x], 1) @ HazardFilter(hm, 1)._w
    assert not (start * np.exp(le - le.max())).sum() > 0  # the linear form underflows
    for mode in ("rank", "expected"):
        fast, ref = HazardFilter(hm, 1, mode), HazardFilter(hm, 1, mode)
        assert fast.update(x).tobytes() == ref._update_rows(x).tobytes()
        assert fast.posterior.tobytes() == ref.posterior.tobytes()
        assert np.isfinite(fast.posterior).all() and fast.posterior.sum() == pytest.approx(1.0)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000), steps=st.integers(1, 25), mode=st.sampled_from(["rank", "expected"]),
       n=st.integers(2, 8))
@example(seed=1224, steps=21, mode="expected", n=6)  # expected ranks 1.35e-12 apart (a fresh clone's CI run)
def test_one_filter_per_robot_equals_a_batch_filter(seed, steps, mode, n):
    hm = model(seed)
    x, active = sequence(seed + 1, steps, n, far=False)
    batch = HazardFilter(hm, n, mode)
    ones = [HazardFilter(hm, 1, mode) for _ in range(n)]
    for t in range(steps):
        hb = batch.update(x[t], active[t])
        for i, f in enumerate(ones):
            h = f.update(x[t, i:i + 1], active[t, i:i + 1])
            assert f.started[0] == batch.started[i]
            np.testing.assert_allclose(f.posterior[0], batch.posterior[i], rtol=0, atol=1e-12)
            if mode == "rank":
                assert h[0] == hb[i]
            else:
                # The expected rank is posterior @ rank: posteriors within 1e-12 per state (checked
                # above) bound it by 1e-12 * sum(rank), not 1e-12 (one row and a batch row of BLAS
                # products round apart, and the filter carries that from step to step).
                assert abs(h[0] - hb[i]) <= 1e-12 * hm.rank.sum()


def test_one_robot_filter_equals_hmmlearn():
    hm = model(0)
    ref = to_gaussian_hmm(hm)
    seq = ref.sample(40, random_state=3)[0]
    filt = HazardFilter(hm, 1, mode="expected")
    for t in range(40):
        h = filt.update(seq[t][None, :])
        want = ref.predict_proba(seq[: t + 1])[-1]
        np.testing.assert_allclose(filt.posterior[0], want, atol=1e-9, rtol=0)
        assert h[0] == pytest.approx(want @ hm.rank, abs=1e-9)
