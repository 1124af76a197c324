"""Stall recovery: a sub-goal for a robot that has stopped getting closer to its target.

Why it exists. Eq 9 is memoryless: the fused command is a function of the current scan and
target bearing only, and such a field has fixed points and limit cycles. A robot facing a wall
with its target to the left stands still when the avoidance's right turn cancels the target's
left turn; a robot whose target lies 1 m from a robot that has already arrived circles that robot
until the time cap (random-20, shipped actor, 20 episodes: every failure was one of the two).
Nothing in the scan tells the actor it has been there for ten seconds.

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
    """Per-robot stall memory for a batch of robots (N = 1 in an agent process)."""

    def __init__(self, config: RecoveryConfig | None = None):
        self.config = config or RecoveryConfig()
        self._window_steps = round(self.config.window_s / self.config.dt_s)
        self.reset(0)

    def reset(self, n_robots: int) -> None:
        n = int(n_robots)
        self.best_m = np.full(n, np.inf)
        self.steps_without_progress = np.zeros(n, int)
        self.detour_steps_left = np.zeros(n, int)
        self.subgoal = np.zeros((n, 2))
        self.detours = np.zeros(n, int)
        """Detours started per robot in this episode (for logs and tests)."""

    @property
    def detouring(self) -> np.ndarray:
        return self.detour_steps_left > 0

    def targets(self, obs: Observation) -> np.ndarray:
        """(N, 2) what the target controller should steer to this step: the target, or the
        sub-goal of a robot on a detour. Call once per control step."""
        cfg = self.config
        if self.best_m.shape[0] != obs.n_robots:
            self.reset(obs.n_robots)
        pos = np.asarray(obs.pose, float)[:, :2]
        goal = np.asarray(obs.goal, float)
        dist = np.hypot(goal[:, 0] - pos[:, 0], goal[:, 1] - pos[:, 1])
        progressed = dist < self.best_m - cfg.min_progress_m
        np.copyto(self.best_m, dist, where=progressed)
        self.steps_without_progress += 1
        self.steps_without_progress[progressed] = 0
        # Why the branches: an agent process calls this for one robot every step, and the
        # common case (nobody detouring, nobody stalled) then costs a few array operations.
        if self.detour_steps_left.any():
            reached = self.detouring & (np.hypot(*(self.subgoal - pos).T) < cfg.reach_m)
            self.detour_steps_left[reached] = 0
            np.maximum(self.detour_steps_left - 1, 0, out=self.detour_steps_left)
        if self.steps_without_progress.max() >= self._window_steps:
            stalled = self.steps_without_progress >= self._window_steps
            for i in np.flatnonzero(stalled & (self.detour_steps_left == 0) & np.asarray(obs.active, bool)):
                self._start_detour(i, obs, pos[i], goal[i])
        if not self.detour_steps_left.any():
            return goal  # read only: the target controller does not write it
        detouring = self.detouring
        out = goal.copy()
        out[detouring] = self.subgoal[detouring]
        return out

    def _start_detour(self, i: int, obs: Observation, pos: np.ndarray, goal: np.ndarray) -> None:
        cfg = self.config
        bearing = float(np.arctan2(goal[1] - pos[1], goal[0] - pos[0]))
        yaw = float(obs.pose[i, 2])
        scan = np.asarray(obs.scan[i], float)
        left, right = bearing + np.pi / 2, bearing - np.pi / 2
        side = left if sector_clearance(scan, left - yaw, cfg.side_sector_rad) >= \
            sector_clearance(scan, right - yaw, cfg.side_sector_rad) else right
        self.subgoal[i] = pos + cfg.detour_m * np.array([np.cos(side), np.sin(side)])
        self.detour_steps_left[i] = round(cfg.detour_s / cfg.dt_s)
        self.detours[i] += 1
        # The detour moves the robot away from the target: measure progress afresh after it.
        self.steps_without_progress[i] = 0
        self.best_m[i] = np.inf


def sector_clearance(scan_m: np.ndarray, bearing_rad: float, half_width_rad: float) -> float:
    """Nearest return of a scan (beam 0 ahead, counter-clockwise, evenly over 360 degrees)
    within +-half_width of a bearing in the robot frame."""
    beams = scan_m.shape[0]
    centre = int(np.round((bearing_rad % (2 * np.pi)) / (2 * np.pi) * beams)) % beams
    half = int(np.round(half_width_rad / (2 * np.pi) * beams))
    return float(scan_m[np.arange(centre - half, centre + half + 1) % beams].min())
