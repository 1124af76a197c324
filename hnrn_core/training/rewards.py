"""The collision-only reward used inside HNRN: eq 5 coverage + a collision penalty.
Nothing about the target: the target controller handles that."""

from __future__ import annotations

import numpy as np

from hnrn_core.policies.hazard import HAZARD_RANGE_M

COLLISION_PENALTY = -100.0
"""Reward of the step on which a robot touches anything; the robot's episode ends there.

Design choice (ours): a penalty of e.g. -10 looks natural, but every coverage reward is negative, so with
gamma = 0.99 living on is worth about coverage / (1 - gamma), e.g. -0.2 / 0.01 = -20 in a normal
scan and -40 in clutter: a -10 crash that ends the episode would be the *better* return and the
actor would learn to crash. -100 = -1 / (1 - gamma) is below the value of living on in any scan
(coverage >= -1), so crashing never pays."""


REWARD_RANGE_M = HAZARD_RANGE_M
"""The HNRN reward's eq-5 coverage looks at the scan clipped here (the hazard evaluator's
near-field view; why: `ddpg_loop.TrainConfig.reward_range_m`). Agents computing the reward of
their own experience use it too, so in-process and distributed training learn the same thing."""


def coverage_reward(scan_m: np.ndarray, range_max_m: float, range_m: float | None = None) -> np.ndarray:
    """Eq 5, R = sum_n [l(n) - L_max], normalized by N * L_max: in [-1, 0], 0 = nothing in sight.
    `range_m` clips the scan first (L_max = that range): the near-field view the hazard evaluator
    uses (`hazard.HAZARD_RANGE_M`); None = the laser's full range."""
    r = float(range_max_m if range_m is None else min(range_m, range_max_m))
    scan = np.clip(np.asarray(scan_m, dtype=np.float64), 0.0, r)
    return (scan - r).sum(axis=1) / (scan.shape[1] * r)


def collision_reward(scan_m: np.ndarray, collided: np.ndarray, range_max_m: float, range_m: float | None = None,
                     penalty: float = COLLISION_PENALTY) -> np.ndarray:
    """Coverage plus `penalty` where `collided`."""
    return coverage_reward(scan_m, range_max_m, range_m) + np.where(np.asarray(collided, bool), penalty, 0.0)
