"""The collision-only reward used inside HNRN (SPEC 3): eq 5 coverage + a collision penalty.
Nothing about the target: the target controller handles that."""

from __future__ import annotations

import numpy as np

COLLISION_PENALTY = -10.0
"""Reward of the step on which a robot touches anything; the robot's episode ends there."""


def coverage_reward(scan_m: np.ndarray, range_max_m: float) -> np.ndarray:
    """Eq 5, R = sum_n [l(n) - L_max], normalized by N * L_max: in [-1, 0], 0 = nothing in sight."""
    scan = np.asarray(scan_m, dtype=np.float64)
    scan = np.clip(scan, 0.0, range_max_m)
    return (scan - range_max_m).sum(axis=1) / (scan.shape[1] * range_max_m)


def collision_reward(scan_m: np.ndarray, collided: np.ndarray, range_max_m: float) -> np.ndarray:
    """Coverage plus COLLISION_PENALTY where `collided`."""
    return coverage_reward(scan_m, range_max_m) + np.where(np.asarray(collided, bool), COLLISION_PENALTY, 0.0)
