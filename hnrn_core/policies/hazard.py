"""Hazard evaluator: a ranked Gaussian HMM over down-sampled laser scans, and the
per-robot online forward filter that turns each new scan into a hazard coefficient lambda_s.

numpy only: the HMM is fitted with hmmlearn offline (`hnrn_core.training.hmm_fit`), but the
agents only need its parameters. The filter is the forward algorithm, one update per step, and
gives exactly hmmlearn's filtered posterior (tests/core/test_hazard.py checks it to 1e-9).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hnrn_core.errors import MissingWeights, UserError
from hnrn_core.policies.numpy_actor import actor_input

HAZARD_BEAMS = 36
"""Design choice (ours): the HMM sees 36 min-pooled sectors of 10 degrees, normalized to [0, 1].
Fewer dimensions than the actor: the hazard is a coarse 'how cluttered' judgement, and a 36-D
diagonal Gaussian per state fits reliably from a few minutes of roll-outs."""

FORMAT_VERSION = 2
"""2: adds `range_m`; version 1 files (without it) still load, with the laser's full range."""

HAZARD_RANGE_M = 1.0
"""Design choice (ours): the HMM observes the scan clipped at 1.0 m (its L_max in eq 5 is then
1.0 m). With the full 3.5 m the arena walls, in view from most of the arena, dominate every
scan's coverage, and the eq-5 ranking tracked walls more than neighbours: lambda_s averaged 5.7
with a robot within 0.5 m and 4.5 with nothing within 1.5 m (correlation with the nearest return
-0.17). Clipped at 1.0 m, open space is one state of rank 1 (lambda_s = 1 whenever nothing is
within 1 m) and lambda_s rises with proximity (correlation -0.72, roll-outs of the noisy target
controller on random-20/32 and circle-16): open space drives to the target, clutter drives
avoidance, as eq 9 means. Not more than 1.0 m: the circle-N targets lie 1.0 m from a wall, and at
1.5 m the wall beside the target kept lambda_s at 2-6 there, so the avoidance term held robots
0.4 m short of their targets for the rest of the episode."""


def hazard_features(scan_m: np.ndarray, range_max_m: float, beams: int = HAZARD_BEAMS,
                    range_m: float | None = None) -> np.ndarray:
    """(N, beams) float64 features of the HMM: min-pooled scan clipped at `range_m` (default the
    laser's max range), divided by that range -> [0, 1]."""
    r = float(range_max_m if range_m is None else min(range_m, range_max_m))
    return actor_input(scan_m, r, beams).astype(np.float64)  # actor_input clips at r after pooling


@dataclass
class HazardModel:
    """Diagonal Gaussian HMM parameters plus the ranking of its states (1 = most open)."""

    startprob: np.ndarray  # (K,)
    transmat: np.ndarray  # (K, K)
    means: np.ndarray  # (K, F)
    covars: np.ndarray  # (K, F) diagonal variances
    rank: np.ndarray  # (K,) int in 1..K: rank[state]
    state_reward: np.ndarray  # (K,) mean eq-5 reward of the training scans of each state
    beams: int = HAZARD_BEAMS
    version: str = "0"
    range_m: float | None = None
    """Features are the scan clipped at this range (None = the laser's max range)."""

    def __post_init__(self):
        self.startprob = np.asarray(self.startprob, float)
        self.transmat = np.asarray(self.transmat, float)
        self.means = np.asarray(self.means, float)
        self.covars = np.asarray(self.covars, float)
        self.rank = np.asarray(self.rank, int)
        self.state_reward = np.asarray(self.state_reward, float)
        k, f = self.means.shape
        if self.transmat.shape != (k, k) or self.startprob.shape != (k,) or self.covars.shape != (k, f) or self.rank.shape != (k,):
            raise UserError(f"hazard model arrays disagree: {k} states x {f} features expected")
        if sorted(self.rank.tolist()) != list(range(1, k + 1)):
            raise UserError(f"hazard model ranking must be a permutation of 1..{k}, got {self.rank.tolist()}")

    @property
    def n_states(self) -> int:
        return int(self.means.shape[0])

    @property
    def n_features(self) -> int:
        return int(self.means.shape[1])

    def log_emission(self, x: np.ndarray) -> np.ndarray:
        """(N, K) log N(x | mean_k, diag covar_k), the same expression as hmmlearn's diag model."""
        x = np.asarray(x, float)
        if x.ndim != 2 or x.shape[1] != self.n_features:
            raise ValueError(f"hazard features must have shape (N, {self.n_features}), got {x.shape}")
        # hmmlearn _log_multivariate_normal_density_diag
        lpr = -0.5 * (self.n_features * np.log(2 * np.pi) + np.sum(np.log(self.covars), 1)
                      + np.sum((self.means ** 2) / self.covars, 1)
                      - 2 * np.dot(x, (self.means / self.covars).T)
                      + np.dot(x ** 2, (1.0 / self.covars).T))
        return lpr

    def save(self, path) -> None:
        np.savez(path, startprob=self.startprob, transmat=self.transmat, means=self.means, covars=self.covars,
                 rank=self.rank, state_reward=self.state_reward, beams=np.int64(self.beams),
                 version=np.array(self.version), format_version=np.int64(FORMAT_VERSION),
                 range_m=np.float64(np.nan if self.range_m is None else self.range_m))

    @classmethod
    def load(cls, path) -> "HazardModel":
        path = Path(path)
        if not path.exists():
            raise MissingWeights(f"hazard model {path} not found: run `hnrn train hmm` or pass --weights-dir")
        with np.load(path) as d:
            fv = int(d["format_version"]) if "format_version" in d.files else -1
            if fv not in (1, FORMAT_VERSION):
                raise UserError(f"hazard model {path} has format version {fv}, this build reads {FORMAT_VERSION}: retrain with `hnrn train hmm`")
            r = float(d["range_m"]) if "range_m" in d.files else float("nan")  # version 1: full range
            return cls(startprob=d["startprob"], transmat=d["transmat"], means=d["means"], covars=d["covars"],
                       rank=d["rank"], state_reward=d["state_reward"], beams=int(d["beams"]), version=str(d["version"]),
                       range_m=None if np.isnan(r) else r)

    def features(self, scan_m: np.ndarray, range_max_m: float) -> np.ndarray:
        """This model's observation of raw scans (N, beams_in) metres."""
        return hazard_features(scan_m, range_max_m, self.beams, self.range_m)


def _logsumexp(a: np.ndarray, axis: int) -> np.ndarray:
    m = np.max(a, axis=axis, keepdims=True)
    m = np.where(np.isfinite(m), m, 0.0)
    return (m + np.log(np.sum(np.exp(a - m), axis=axis, keepdims=True))).squeeze(axis)


LAMBDA_MODES = ("rank", "expected")


class HazardFilter:
    """One forward-filter state per robot. `update` does one step of the forward algorithm in
    log space (as hmmlearn does) and maps the filtered posterior to lambda_s:
    'rank' = rank of the most probable state; 'expected' = expected rank under the posterior."""

    def __init__(self, model: HazardModel, n_robots: int, mode: str = "rank"):
        if mode not in LAMBDA_MODES:
            raise UserError(f"unknown lambda mode {mode!r}: use one of {', '.join(LAMBDA_MODES)}")
        self.model = model
        self.n_robots = int(n_robots)
        self.mode = mode
        # log N(x | mu_k, diag var_k) = c_k + x . (mu_k / var_k) - 0.5 x^2 . (1 / var_k), constants cached
        m, v = model.means, model.covars
        self._c = -0.5 * (model.n_features * np.log(2 * np.pi) + np.log(v).sum(1) + (m ** 2 / v).sum(1))
        self._w = np.ascontiguousarray(np.concatenate([(m / v).T, (-0.5 / v).T], axis=0))  # (2F, K)
        self._rank = model.rank.astype(float)
        self._rank_list = self._rank.tolist()
        self.reset()

    def reset(self) -> None:
        self._post = np.full((self.n_robots, self.model.n_states), 1.0 / self.model.n_states)
        self.started = np.zeros(self.n_robots, bool)
        self.hazard = np.ones(self.n_robots)
        self._started_one = False  # started[0] as a Python bool, for `_update_one`

    @property
    def posterior(self) -> np.ndarray:
        """(N, K) filtered state probabilities P(z_t | x_1..t)."""
        return self._post.copy()

    def update(self, obs_features: np.ndarray, active: np.ndarray | None = None) -> np.ndarray:
        """One forward step for the active robots; returns hazard coefficients (N,) in [1, K].

        Every agent runs this each step for one robot, so the common cases skip work without
        changing a value: all robots active (no masking), all or none started (no np.where:
        the same rows are picked), the ranks as floats made once."""
        if self.n_robots == 1:
            return self._update_one(obs_features, active)
        return self._update_rows(obs_features, active)

    def _update_rows(self, obs_features: np.ndarray, active: np.ndarray | None = None) -> np.ndarray:
        """`update` for any number of robots (the general form; `_update_one` is its N = 1 case)."""
        x = np.asarray(obs_features, float)
        if x.shape[0] != self.n_robots:
            raise ValueError(f"hazard filter has {self.n_robots} robots, got features for {x.shape[0]}")
        if active is None:
            all_active = True
        else:
            act = np.asarray(active, bool)
            if not act.any():
                return self.hazard.copy()
            all_active = bool(act.all())
        xa = x if all_active else x[act]
        if xa.shape[1] != self.model.n_features:
            raise ValueError(f"hazard features must have {self.model.n_features} columns, got {xa.shape[1]}")
        le = self._c + np.concatenate([xa, xa * xa], axis=1) @ self._w
        prev = self._post if all_active else self._post[act]
        started = self.started if all_active else self.started[act]
        # alpha_t(j) = b_j(x_t) * sum_i alpha_{t-1}(i) a_ij, started with pi_j b_j(x_1), normalized
        # each step. Linear space with the emission shifted by its row maximum: the same posterior
        # as hmmlearn's log-space forward pass (to ~1e-15) at a fraction of the cost.
        if started.all():
            pred = prev @ self.model.transmat
        elif started.any():
            pred = np.where(started[:, None], prev @ self.model.transmat, self.model.startprob[None, :])
        else:
            pred = np.broadcast_to(self.model.startprob, le.shape)
        alpha = pred * np.exp(le - le.max(axis=1, keepdims=True))
        total = alpha.sum(axis=1, keepdims=True)
        if not (total > 0).all():  # every state underflowed in some row: redo those rows in log space
            bad = ~(total[:, 0] > 0)
            la = np.log(np.maximum(pred[bad], 1e-300)) + le[bad]
            la -= _logsumexp(la, axis=1)[:, None]
            alpha[bad] = np.exp(la)
            total[bad] = 1.0
        post = alpha / total
        if all_active:
            self._post = post
            self.started[:] = True
        else:
            self._post[act] = post
            self.started[act] = True
        h = self._rank[np.argmax(post, axis=1)] if self.mode == "rank" else post @ self._rank
        if all_active:
            self.hazard[:] = h
        else:
            self.hazard[act] = h
        return self.hazard.copy()

    def _update_one(self, obs_features: np.ndarray, active: np.ndarray | None) -> np.ndarray:
        """`update` for one robot (an agent process), bit for bit the general code at N = 1.

        Why a second form: an agent runs this every step on cold caches, where each numpy call
        costs several microseconds. The same numpy operations on the same (1, .) shapes (so the
        same BLAS calls: a (1, .) product rounds differently from a row of an (N, .) one, in
        this form as in the general one), with the bookkeeping in Python: the row maximum and
        the sum as whole-array reductions (one row: the same elements in the same order), the
        exp, product and division in place, the rank looked up in a list, the started flag a
        bool. tests/core/test_hazard_one_robot.py compares both forms over random sequences."""
        if active is not None and not np.asarray(active, bool).reshape(-1)[0]:
            return self.hazard.copy()
        x = np.asarray(obs_features, float)
        if x.shape != (1, self.model.n_features):
            raise ValueError(f"hazard filter has 1 robot with {self.model.n_features} features, got shape {x.shape}")
        le = self._c + np.concatenate([x, x * x], axis=1) @ self._w
        if self._started_one:
            pred = self._post @ self.model.transmat
        else:
            pred = self.model.startprob[None, :]
        # np.maximum.reduce / np.add.reduce over all axes are what .max() / .sum() call, without
        # their Python wrappers (the same values)
        alpha = np.subtract(le, np.maximum.reduce(le, axis=None), out=le)
        np.exp(alpha, out=alpha)
        alpha *= pred
        total = np.add.reduce(alpha, axis=None)
        if not total > 0:  # every state underflowed: the log-space form, as `update` does
            la = np.log(np.maximum(pred, 1e-300)) + (self._c + np.concatenate([x, x * x], axis=1) @ self._w)
            la -= _logsumexp(la, axis=1)[:, None]
            alpha = np.exp(la)
            total = 1.0
        post = np.divide(alpha, total, out=alpha)
        self._post = post
        if not self._started_one:
            self.started[0] = True
            self._started_one = True
        h = self._rank_list[int(post.argmax())] if self.mode == "rank" else float((post @ self._rank)[0])
        self.hazard[0] = h
        return self.hazard.copy()
