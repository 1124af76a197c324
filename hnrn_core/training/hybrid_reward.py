"""The hybrid reward of end-to-end navigation RL (Long et al. 2018): target and
avoidance in one scalar. Used by the e2e-rl baseline (PPO) and by the DDPG regimes `hybrid`
and `two-stage` of Fig 4; HNRN itself uses the collision-only reward (`rewards.py`).

r = r_goal + r_collision + r_rotation, per robot and step:
- r_goal = ARRIVAL on the step a robot arrives, else PROGRESS * (d_{t-1} - d_t) (metres gained);
- r_collision = COLLISION on the step a robot touches anything (its episode ends there);
- r_rotation = ROTATION * |w| when |w| > ROTATION_THRESHOLD (rad/s).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class HybridReward:
    arrival: float = 15.0
    """Reward of the step on which the robot reaches its target (replaces the progress term)."""
    progress: float = 2.5
    """Per metre of distance to the target gained during the step."""
    collision: float = -15.0
    """Reward of the step on which the robot touches a robot, a wall or an obstacle."""
    rotation: float = -0.1
    """Per rad/s of turn rate above the threshold."""
    rotation_threshold_rps: float = 1.05
    """As specified for the baseline (Long et al. use 0.7 with their own w limit). With our
    w_max = 1.0 rad/s the term never fires; it is kept so the reward is the specified one."""

    def __call__(self, prev_distance_m, distance_m, arrived, collided, w_rps) -> np.ndarray:
        prev_distance_m = np.asarray(prev_distance_m, dtype=np.float64)
        distance_m = np.asarray(distance_m, dtype=np.float64)
        arrived = np.asarray(arrived, bool)
        collided = np.asarray(collided, bool)
        w = np.abs(np.asarray(w_rps, dtype=np.float64))
        goal = np.where(arrived, self.arrival, self.progress * (prev_distance_m - distance_m))
        hit = np.where(collided, self.collision, 0.0)
        spin = np.where(w > self.rotation_threshold_rps, self.rotation * w, 0.0)
        return goal + hit + spin


def goal_distance(state) -> np.ndarray:
    """Distance (N,) of each robot of a WorldState to its target, metres."""
    return np.hypot(state.goal[:, 0] - state.x, state.goal[:, 1] - state.y)
