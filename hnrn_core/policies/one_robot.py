"""Eqs 6-9 for one robot, as an agent process runs them every step (N = 1).

Why a second form. `target_velocity` and `fuse` work on (N, .) arrays, about twenty numpy calls
between them; for one robot each call handles one or two numbers, and in an agent process every
call is paid on cold caches (32 agents share 2 cores, each woken once per step), a few
microseconds apiece. Here the same operations run on Python floats, with numpy's own arctan2,
cos and sin on the angle (Python's math.atan2 differs from numpy's in the last bit) and
numpy's tie and NaN rules for clip. IEEE subtraction, multiplication, addition and the float
remainder are the same in Python and numpy, so the results are the batch forms' bit for bit
(tests/core/test_one_robot_path.py compares them); HNRNPolicy.act uses these when N = 1.
"""

from __future__ import annotations

import math

import numpy as np

from hnrn_core.geometry import TWO_PI


def target_velocity_one(pose: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """`target_velocity` for a (1, 3) pose and a (1, 2) goal -> (1, 2)."""
    (x, y, yaw), = np.asarray(pose, np.float64).tolist()
    (gx, gy), = np.asarray(goal, np.float64).tolist()
    # wrap_angle(arctan2(dy, dx) - yaw) = (a + pi) % 2 pi - pi, in the same order
    angle = (float(np.arctan2(gy - y, gx - x)) - yaw + math.pi) % TWO_PI - math.pi
    return np.array([[float(np.cos(angle)), float(np.sin(angle))]])


def clip_unit(x: float) -> float:
    """np.clip(x, -1, 1) for a float: x itself unless beyond a bound (NaN and -0.0 kept)."""
    return -1.0 if x < -1.0 else (1.0 if x > 1.0 else x)


def fuse_one(v_target: np.ndarray, v_collision: np.ndarray, hazard: np.ndarray, lambda1: float,
             lambda2: float) -> np.ndarray:
    """`fuse` (eq 9, clipped) for one robot: (1, 2), (1, 2), (1,) -> (1, 2). The products are
    grouped as numpy evaluates `lambda1 * vt + lambda2 * h * vc`."""
    (t0, t1), = np.asarray(v_target, float).tolist()
    (c0, c1), = np.asarray(v_collision, float).tolist()
    (h,) = np.asarray(hazard, float).reshape(1).tolist()
    k = lambda2 * h
    return np.array([[clip_unit(lambda1 * t0 + k * c0), clip_unit(lambda1 * t1 + k * c1)]])
