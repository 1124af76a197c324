"""Fit the hazard evaluator: hmmlearn GaussianHMM, 10 states, diagonal covariances,
on per-robot laser sequences; then rank the states by the mean eq-5 reward of the scans each
state explains (Viterbi assignment): the most open state gets rank 1, the most cluttered 10."""

from __future__ import annotations

import numpy as np
from hmmlearn.hmm import GaussianHMM

from hnrn_core.policies.hazard import HazardModel

N_STATES = 10


def fit_gaussian_hmm(features: np.ndarray, lengths: np.ndarray, n_states: int = N_STATES, seed: int = 0,
                     n_iter: int = 50) -> GaussianHMM:
    """Baum-Welch from a k-means start. hmmlearn's own start puts every state's variance at the
    variance of all the data, from which EM can collapse all states onto the global mean (it does
    on three well separated clusters); starting each state at its cluster's own variance does not."""
    from sklearn.cluster import KMeans

    x = np.asarray(features, float)
    km = KMeans(n_clusters=n_states, random_state=seed, n_init=3).fit(x)
    covars = np.array([x[km.labels_ == k].var(axis=0) if np.sum(km.labels_ == k) > 1 else x.var(axis=0)
                       for k in range(n_states)]) + 1e-3
    model = GaussianHMM(n_components=n_states, covariance_type="diag", n_iter=n_iter, random_state=seed,
                        min_covar=1e-4, tol=1e-3, init_params="st")
    model.means_ = km.cluster_centers_
    model.covars_ = covars
    model.fit(x, lengths)
    return model


def rank_states(model: GaussianHMM, features: np.ndarray, lengths: np.ndarray, coverage: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rank (K,), state_reward (K,)): rank 1 = highest mean eq-5 reward (most open)."""
    states = model.predict(features, lengths)
    k = model.n_components
    reward = np.empty(k)
    for s in range(k):
        sel = states == s
        # A state that explains no training scan is judged by its mean scan (features are l/L_max).
        reward[s] = coverage[sel].mean() if sel.any() else float(np.mean(model.means_[s] - 1.0))
    order = np.argsort(-reward, kind="stable")  # most open first
    rank = np.empty(k, int)
    rank[order] = np.arange(1, k + 1)
    return rank, reward


def to_hazard_model(model: GaussianHMM, rank: np.ndarray, state_reward: np.ndarray, beams: int, version: str,
                    range_m: float | None = None) -> HazardModel:
    covars = np.array([np.diag(c) for c in model.covars_])  # covars_ is (K, F, F) for diag models
    return HazardModel(startprob=model.startprob_, transmat=model.transmat_, means=model.means_, covars=covars,
                       rank=rank, state_reward=state_reward, beams=beams, version=version, range_m=range_m)


def to_gaussian_hmm(hm: HazardModel) -> GaussianHMM:
    """The hmmlearn model with the same parameters (for reference decoding in tests and benches)."""
    m = GaussianHMM(n_components=hm.n_states, covariance_type="diag")
    m.n_features = hm.n_features
    m.startprob_ = hm.startprob
    m.transmat_ = hm.transmat
    m.means_ = hm.means
    m.covars_ = hm.covars
    return m
