"""The one policy interface every method shares (HNRN, ORCA, supervised, end-to-end RL, ...).

A policy sees a batch of robots at once (N = 1 in a distributed agent process) and returns
normalized actions (v_x, v_z) in [-1, 1]^2; `to_cmd_vel` scales them to (v m/s, w rad/s).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from hnrn_core.config import WorldConfig


@dataclass(frozen=True)
class Observation:
    """What each robot knows at one step: its own scan, pose, velocity and target."""

    scan: np.ndarray  # (N, beams) metres
    pose: np.ndarray  # (N, 3) x, y, yaw
    velocity: np.ndarray  # (N, 2) v m/s, w rad/s
    goal: np.ndarray  # (N, 2)
    radius: np.ndarray  # (N,)
    active: np.ndarray  # (N,) bool: not arrived, collided or lost
    range_max_m: float = 3.5
    robot_ids: np.ndarray | None = None  # (N,) global indices, for policies keeping per-robot state

    @property
    def n_robots(self) -> int:
        return int(self.pose.shape[0])


@runtime_checkable
class Policy(Protocol):
    name: str

    def reset(self, n_robots: int, seed: int = 0) -> None:
        """Start an episode: clear per-robot memory (filters, histories)."""

    def act(self, obs: Observation) -> np.ndarray:
        """Normalized actions (N, 2) in [-1, 1]."""


def to_cmd_vel(action: np.ndarray, config: WorldConfig) -> np.ndarray:
    """Normalized (v_x, v_z) in [-1, 1] -> (v m/s, w rad/s)."""
    a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    return a * np.array([config.v_max_mps, config.w_max_rps])
