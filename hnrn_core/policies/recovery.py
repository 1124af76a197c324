"""Stall recovery: a sub-goal for a robot that has stopped getting closer to its target.

Why it exists. Eq 9 is memoryless: the fused command is a function of the current scan and
target bearing only, and such a field has fixed points and limit cycles. A robot facing a wall
with its target to the left stands still when the avoidance's right turn cancels the target's
left turn; a robot whose target lies 1 m from a robot that has already arrived circles that robot
until the time cap (random-20, session 4's actor, 20 episodes: every failure was one of the two).
With session 5's corridor-prior actor, two robots meeting exactly head-on brake for each other
and stand still the same way. Nothing in the scan tells the actor it has been there for ten
seconds.

What it does (our addition to the paper's hierarchy, measured by `hnrn evaluate --no-recovery`;
the ablation `hnrn-paper` has none of the additions).
Each robot remembers the best distance to its target so far. When that has not improved by
`min_progress_m` for `window_s`, the target controller is handed a sub-goal instead of the
target for `detour_s` (or until the robot is within `reach_m` of it): a point `detour_m` away,
perpendicular to the target bearing, on the side whose laser sector is more open. The avoidance
and eq 9 stay as they are: the detour is only another target, so it is avoided around like one.
The memory is per robot and depends only on that robot's own pose, target and scan, so an agent
process running one robot decides exactly as the in-process batch does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hnrn_core.policies.base import Observation


@dataclass(frozen=True)
class RecoveryConfig:
    window_s: float = 8.0
    """No progress for this long starts a detour. 4 s and 6 s detoured robots that were only
    waiting for a neighbour to pass (random-20, 20 episodes: 0.45 and 0.75 success vs 0.80)."""
    min_progress_m: float = 0.5
    """What counts as progress: the best distance to the target shrinking by this much."""
    detour_s: float = 3.0
    detour_m: float = 1.5
    reach_m: float = 0.3
    """A detour ends early when the robot is this close to its sub-goal (the arrival radius)."""
    side_sector_rad: float = np.pi / 6
    """The openness of a side is the nearest return within +-this of the sub-goal's bearing."""
    dt_s: float = 0.1


class StallRecovery:
    """Per-robot stall memory for a batch of robots (N = 1 in an agent process).

    Two code paths, one decision. A batch (N > 1, in-process evaluation and training) works on
    arrays. One robot (an agent process, every step) keeps its memory in Python floats and ints
    and makes two numpy calls in the common case instead of about fifteen: an agent acts on
    cold caches (32 processes share 2 cores), where each numpy call costs microseconds of cache
    misses. The one-robot path computes the same values with the same functions (np.hypot and
    np.arctan2 on the hot values, Python arithmetic where numpy's elementwise arithmetic gives the
    same IEEE result), so an agent decides bit for bit as its row of the batch does
    (tests/core/test_one_robot_path.py compares the two)."""

    def __init__(self, config: RecoveryConfig | None = None):
        self.config = config or RecoveryConfig()
        self._window_steps = round(self.config.window_s / self.config.dt_s)
        self._detour_steps = round(self.config.detour_s / self.config.dt_s)
        self.reset(0)

    def reset(self, n_robots: int) -> None:
        n = int(n_robots)
        self._n = n
        if n == 1:
            self._one = _OneRobot()
            return
        self._one = None
        self._best_m = np.full(n, np.inf)
        self._idle = np.zeros(n, int)
        self._left = np.zeros(n, int)
        self._subgoal = np.zeros((n, 2))
        self._detours = np.zeros(n, int)

    # The memory as arrays, whichever path keeps it (copies for one robot: read them, do not write).
    @property
    def best_m(self) -> np.ndarray:
        """(N,) best distance to the target since the last detour (inf: none yet)."""
        return np.array([self._one.best_m]) if self._one is not None else self._best_m

    @property
    def steps_without_progress(self) -> np.ndarray:
        return np.array([self._one.idle]) if self._one is not None else self._idle

    @property
    def detour_steps_left(self) -> np.ndarray:
        return np.array([self._one.left]) if self._one is not None else self._left

    @property
    def subgoal(self) -> np.ndarray:
        """(N, 2) each robot's last sub-goal (zeros before its first detour)."""
        return np.array([self._one.subgoal]) if self._one is not None else self._subgoal

    @property
    def detours(self) -> np.ndarray:
        """Detours started per robot in this episode (for logs and tests)."""
        return np.array([self._one.detours]) if self._one is not None else self._detours

    @property
    def detouring(self) -> np.ndarray:
        return self.detour_steps_left > 0

    def targets(self, obs: Observation) -> np.ndarray:
        """(N, 2) what the target controller should steer to this step: the target, or the
        sub-goal of a robot on a detour. Call once per control step."""
        if self._n != obs.n_robots:
            self.reset(obs.n_robots)
        if self._one is not None:
            return self._targets_one(obs)
        cfg = self.config
        pos = np.asarray(obs.pose, float)[:, :2]
        goal = np.asarray(obs.goal, float)
        dist = np.hypot(goal[:, 0] - pos[:, 0], goal[:, 1] - pos[:, 1])
        progressed = dist < self._best_m - cfg.min_progress_m
        np.copyto(self._best_m, dist, where=progressed)
        self._idle += 1
        self._idle[progressed] = 0
        if self._left.any():
            reached = (self._left > 0) & (np.hypot(*(self._subgoal - pos).T) < cfg.reach_m)
            self._left[reached] = 0
            np.maximum(self._left - 1, 0, out=self._left)
        if self._idle.max() >= self._window_steps:
            stalled = self._idle >= self._window_steps
            for i in np.flatnonzero(stalled & (self._left == 0) & np.asarray(obs.active, bool)):
                sub = self._subgoal_for(pos[i, 0], pos[i, 1], goal[i, 0], goal[i, 1], float(obs.pose[i, 2]), obs.scan[i])
                self._subgoal[i] = sub
                self._left[i] = self._detour_steps
                self._detours[i] += 1
                # The detour moves the robot away from the target: measure progress afresh after it.
                self._idle[i] = 0
                self._best_m[i] = np.inf
        if not self._left.any():
            return goal  # read only: the target controller does not write it
        detouring = self._left > 0
        out = goal.copy()
        out[detouring] = self._subgoal[detouring]
        return out

    def _targets_one(self, obs: Observation) -> np.ndarray:
        """`targets` for one robot, step for step the batch path's operations on its row."""
        cfg, m = self.config, self._one
        (px, py, yaw), = obs.pose.tolist()
        (gx, gy), = obs.goal.tolist()
        dist = float(np.hypot(gx - px, gy - py))
        if dist < m.best_m - cfg.min_progress_m:
            m.best_m = dist
            m.idle = 0
        else:
            m.idle += 1
        if m.left > 0:
            sx, sy = m.subgoal
            m.left = 0 if np.hypot(sx - px, sy - py) < cfg.reach_m else m.left - 1
        if m.idle >= self._window_steps and m.left == 0 and bool(obs.active[0]):
            m.subgoal = tuple(self._subgoal_for(px, py, gx, gy, yaw, obs.scan[0]).tolist())
            m.left = self._detour_steps
            m.detours += 1
            m.idle = 0
            m.best_m = np.inf
        if m.left == 0:
            return np.asarray(obs.goal, float)  # read only, as in the batch path
        return np.array([m.subgoal])

    def _subgoal_for(self, px: float, py: float, gx: float, gy: float, yaw: float, scan: np.ndarray) -> np.ndarray:
        """(2,) a robot's detour sub-goal: `detour_m` from it, perpendicular to the target
        bearing, on the side whose laser sector is more open. Both paths call this."""
        cfg = self.config
        bearing = float(np.arctan2(gy - py, gx - px))
        scan = np.asarray(scan, float)
        left, right = bearing + np.pi / 2, bearing - np.pi / 2
        side = left if sector_clearance(scan, left - yaw, cfg.side_sector_rad) >= \
            sector_clearance(scan, right - yaw, cfg.side_sector_rad) else right
        return np.array([px, py]) + cfg.detour_m * np.array([np.cos(side), np.sin(side)])


class _OneRobot:
    """One robot's stall memory as Python numbers (see `StallRecovery`)."""

    __slots__ = ("best_m", "idle", "left", "subgoal", "detours")

    def __init__(self):
        self.best_m = np.inf
        self.idle = 0
        self.left = 0
        self.subgoal = (0.0, 0.0)
        self.detours = 0


def sector_clearance(scan_m: np.ndarray, bearing_rad: float, half_width_rad: float) -> float:
    """Nearest return of a scan (beam 0 ahead, counter-clockwise, evenly over 360 degrees)
    within +-half_width of a bearing in the robot frame."""
    beams = scan_m.shape[0]
    centre = int(np.round((bearing_rad % (2 * np.pi)) / (2 * np.pi) * beams)) % beams
    half = int(np.round(half_width_rad / (2 * np.pi) * beams))
    return float(scan_m[np.arange(centre - half, centre + half + 1) % beams].min())
