"""Target-driven controller, paper eqs 6-8."""

from __future__ import annotations

import numpy as np

from hnrn_core.geometry import wrap_angle
from hnrn_core.policies.base import Observation, PolicyBase


def target_velocity(pose: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """(forward, turn) = (cos a, sin a) with a the bearing of the target in the robot frame.

    The paper writes arctan((Xt - Xa) / (Yt - Ya)); we use atan2 on (dy, dx) with the x-axis
    convention of the yaw, wrapped to [-pi, pi], which is what the paper means.
    """
    pose = np.asarray(pose, dtype=np.float64).reshape(-1, 3)
    goal = np.asarray(goal, dtype=np.float64).reshape(-1, 2)
    angle = wrap_angle(np.arctan2(goal[:, 1] - pose[:, 1], goal[:, 0] - pose[:, 0]) - pose[:, 2])
    return np.stack([np.cos(angle), np.sin(angle)], axis=1)


class TargetPolicy(PolicyBase):
    """The target controller alone: the best decision in the absence of obstacles."""

    name = "target"

    def reset(self, n_robots: int, seed: int = 0) -> None:
        pass

    def act(self, obs: Observation) -> np.ndarray:
        return target_velocity(obs.pose, obs.goal)
