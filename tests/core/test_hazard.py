"""Hazard evaluator: the numpy forward filter equals hmmlearn's filtered posterior; fitting
recovers a known model; ranking orders states by eq-5 reward; save/load round trip."""

import numpy as np
import pytest
from hmmlearn.hmm import GaussianHMM

from hnrn_core.policies.hazard import HazardFilter, HazardModel, hazard_features
from hnrn_core.training.hmm_fit import fit_gaussian_hmm, rank_states, to_gaussian_hmm, to_hazard_model


def random_model(k=10, f=36, seed=0) -> HazardModel:
    rng = np.random.default_rng(seed)
    tm = rng.random((k, k)) + np.eye(k) * 5
    tm /= tm.sum(1, keepdims=True)
    sp = rng.random(k)
    return HazardModel(startprob=sp / sp.sum(), transmat=tm, means=rng.random((k, f)),
                       covars=rng.uniform(0.01, 0.05, (k, f)), rank=rng.permutation(k) + 1,
                       state_reward=np.zeros(k), version="test")


def test_filter_equals_hmmlearn_filtered_posterior():
    hm = random_model()
    ref = to_gaussian_hmm(hm)
    # Two robots with different sequences; the filter runs them side by side.
    seqs = [ref.sample(40, random_state=s)[0] for s in (1, 2)]
    filt = HazardFilter(hm, 2, mode="expected")
    for t in range(40):
        h = filt.update(np.stack([seqs[0][t], seqs[1][t]]))
        for r in range(2):
            # The last row of the smoothed posterior of x_1..t is the filtered posterior at t.
            want = ref.predict_proba(seqs[r][: t + 1])[-1]
            np.testing.assert_allclose(filt.posterior[r], want, atol=1e-9, rtol=0)
            assert h[r] == pytest.approx(want @ hm.rank, abs=1e-9)


def test_inactive_robots_keep_their_state_and_rank_mode():
    hm = random_model(seed=3)
    filt = HazardFilter(hm, 2, mode="rank")
    x = np.random.default_rng(0).random((2, 36))
    filt.update(x)
    before = filt.posterior.copy()
    h = filt.update(x[::-1], active=np.array([True, False]))
    np.testing.assert_array_equal(filt.posterior[1], before[1])
    assert h[0] == hm.rank[np.argmax(filt.posterior[0])]
    assert set(np.unique(h)) <= set(range(1, 11))


def test_fit_recovers_a_known_model():
    true = GaussianHMM(n_components=3, covariance_type="diag")
    true.n_features = 2
    true.startprob_ = np.array([0.6, 0.3, 0.1])
    true.transmat_ = np.array([[0.9, 0.05, 0.05], [0.05, 0.9, 0.05], [0.05, 0.05, 0.9]])
    true.means_ = np.array([[0.0, 0.0], [3.0, 3.0], [-3.0, 3.0]])
    true.covars_ = np.full((3, 2), 0.2)
    X, _ = true.sample(3000, random_state=1)
    lengths = np.array([1000, 1000, 1000])
    fitted = fit_gaussian_hmm(X, lengths, n_states=3, seed=0, n_iter=100)
    order = [int(np.argmin(np.linalg.norm(fitted.means_ - m, axis=1))) for m in true.means_]
    assert sorted(order) == [0, 1, 2]
    np.testing.assert_allclose(fitted.means_[order], true.means_, atol=0.1)
    np.testing.assert_allclose(fitted.transmat_[np.ix_(order, order)], true.transmat_, atol=0.05)


def test_ranking_gives_rank_one_to_the_most_open_state():
    rng = np.random.default_rng(0)
    # Three well separated clusters of 'scans' with known openness.
    levels = np.array([0.9, 0.2, 0.5])
    X = np.concatenate([rng.normal(l, 0.02, (300, 4)) for l in levels])
    coverage = np.concatenate([np.full(300, l - 1.0) for l in levels])
    m = fit_gaussian_hmm(X, np.array([300, 300, 300]), n_states=3, seed=0)
    rank, reward = rank_states(m, X, np.array([300, 300, 300]), coverage)
    state_of = [int(np.argmin(np.abs(m.means_[:, 0] - l))) for l in levels]
    assert [rank[s] for s in state_of] == [1, 3, 2]
    assert reward[state_of[0]] == pytest.approx(-0.1, abs=1e-6)
    hm = to_hazard_model(m, rank, reward, beams=4, version="v")
    np.testing.assert_allclose(hm.covars, np.array([np.diag(c) for c in m.covars_]))


def test_save_load_round_trip(tmp_path):
    hm = random_model()
    hm.save(tmp_path / "hmm.npz")
    back = HazardModel.load(tmp_path / "hmm.npz")
    for k in ("startprob", "transmat", "means", "covars", "rank"):
        np.testing.assert_array_equal(getattr(back, k), getattr(hm, k))
    assert back.version == "test" and back.beams == hm.beams


def test_bad_ranking_is_rejected():
    hm = random_model()
    from hnrn_core.errors import UserError

    with pytest.raises(UserError, match="permutation"):
        HazardModel(hm.startprob, hm.transmat, hm.means, hm.covars, np.ones(10, int), hm.state_reward)


def test_features_are_min_pooled_and_normalized():
    scan = np.full((1, 360), 3.5)
    scan[0, 7] = 0.7  # inside sector 1 (beams 5..14 after centring sector 0 on beam 0)
    f = hazard_features(scan, 3.5)
    assert f.shape == (1, 36)
    assert f[0, 1] == pytest.approx(0.2)
    assert np.all(np.delete(f[0], 1) == 1.0)


def test_near_field_features_clip_at_the_hazard_range():
    scan = np.full((1, 360), 3.5)
    scan[0, 7] = 0.75  # sector 1
    scan[0, 95] = 2.5  # sector 9: beyond the 1.5 m hazard range, so it reads as open
    f = hazard_features(scan, 3.5, range_m=1.5)
    assert f[0, 1] == pytest.approx(0.5)
    assert np.all(np.delete(f[0], 1) == 1.0)
    # A range beyond the laser's is the laser's.
    np.testing.assert_array_equal(hazard_features(scan, 3.5, range_m=9.0), hazard_features(scan, 3.5))


def test_range_is_saved_and_a_version_1_file_reads_with_the_full_range(tmp_path):
    from hnrn_core.errors import UserError

    hm = random_model()
    hm.range_m = 1.5
    hm.save(tmp_path / "near.npz")
    back = HazardModel.load(tmp_path / "near.npz")
    assert back.range_m == 1.5
    scan = np.full((2, 360), 1.0)
    np.testing.assert_allclose(back.features(scan, 3.5), np.full((2, 36), 1.0 / 1.5), rtol=1e-6)
    with np.load(tmp_path / "near.npz") as d:
        old = {k: d[k] for k in d.files if k != "range_m"}
    old["format_version"] = np.int64(1)
    np.savez(tmp_path / "old.npz", **old)
    assert HazardModel.load(tmp_path / "old.npz").range_m is None
    old["format_version"] = np.int64(7)
    np.savez(tmp_path / "future.npz", **old)
    with pytest.raises(UserError, match="format version 7.*hnrn train hmm"):
        HazardModel.load(tmp_path / "future.npz")


def test_shipped_hazard_model_is_near_field_and_open_space_is_rank_one():
    from hnrn_core.policies.hazard import HAZARD_RANGE_M
    from hnrn_core.policies.hnrn import WEIGHTS_DIR

    hm = HazardModel.load(WEIGHTS_DIR / "hmm.npz")
    assert hm.range_m == HAZARD_RANGE_M
    filt = HazardFilter(hm, 1)
    open_scan = np.full((1, 360), 3.5)
    for _ in range(5):
        lam = filt.update(hm.features(open_scan, 3.5))
    assert lam[0] == 1.0
    # Two robots face to face at 0.6 m between centres, in the middle of the arena: real scans.
    from hnrn_core.scenarios.base import Scenario
    from hnrn_core.world import World

    sc = Scenario(name="pair", seed=0, starts=np.array([[-0.3, 0.0], [0.3, 0.0]]), yaws=np.array([0.0, np.pi]),
                  goals=np.array([[3.0, 0.0], [-3.0, 0.0]]), radii=np.full(2, 0.225))
    scans = World(sc).scans()
    filt = HazardFilter(hm, 2)
    for _ in range(5):
        lam = filt.update(hm.features(scans, 3.5))
    assert np.all(lam >= 2.0), lam
