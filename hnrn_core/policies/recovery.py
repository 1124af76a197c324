"""Stall recovery: a sub-goal for a robot that has stopped getting closer to its target.

Why it exists. Eq 9 is memoryless: the fused command is a function of the current scan and
target bearing only, and such a field has fixed points and limit cycles. A robot facing a wall
with its target to the left stands still when the avoidance's right turn cancels the target's
left turn; a robot whose target lies 1 m from a robot that has already arrived circles that robot
until the time cap; with the paper's scan-only actor two robots meeting exactly head-on brake
for each other and stand still the same way. Nothing in one scan tells the actor it has been
there for ten seconds. The shipped memory actor resolves most encounters itself
(`hnrn evaluate --json` reports `recovery_share`, the share of robot-steps in a detour); the
recovery stays as the safety net for the rest.

What it does (our addition to the paper's hierarchy, measured by `hnrn evaluate --no-recovery`;
the ablation `hnrn-paper` has none of the additions).
Each robot remembers the best distance to its target so far. When that has not improved by
`min_progress_m` for `window_s` (or sooner: when the robot has not moved `still_m` for
`still_s`), the target controller is handed a sub-goal instead of the target for `detour_s`
(or until the robot is within `reach_m` of it): a point `detour_m` away, perpendicular to the
target bearing, on the side whose laser sector is more open. The detour starts with a turn in
place until the robot faces the sub-goal (`turn_first_deg`, `turn_in_place`); then the
avoidance and eq 9 drive as they always do: the detour is only another target, so it is
avoided around like one.
The memory is per robot and depends only on that robot's own pose, target and scan, so an agent
process running one robot decides exactly as the in-process batch does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hnrn_core.policies.approach import CORRIDOR_MARGIN_M, corridor_clear
from hnrn_core.policies.base import Observation


@dataclass(frozen=True)
class RecoveryConfig:
    window_s: float = 8.0
    """No progress for this long starts a detour. 4 s and 6 s detoured robots that were only
    waiting for a neighbour to pass (random-20, 20 episodes: 0.45 and 0.75 success vs 0.80)."""
    min_progress_m: float = 0.5
    """What counts as progress: the best distance to the target shrinking by this much."""
    still_s: float | None = 3.0
    """A robot that has not moved `still_m` from where it stood for this long counts as stalled
    at once, without waiting out `window_s` (None: only the window). See `targets`. With the
    turn in place, 2, 3 and 4 s measured alike (random-20 / random-32, the scan-only actor)."""
    still_m: float = 0.1
    detour_s: float = 3.0
    detour_m: float = 1.5
    reach_m: float = 0.3
    """A detour ends early when the robot is this close to its sub-goal (the arrival radius)."""
    side_sector_rad: float = np.pi / 6
    """The openness of a side is the nearest return within +-this of the sub-goal's bearing."""
    turn_first_deg: float | None = 20.0
    """A detour starts with a turn in place towards the sub-goal, until it lies within +-this
    of the heading (None: drive off at once). See `turn_in_place`. 10 degrees did the same;
    the turn without the standstill trigger did nothing (seeds 1000-1029: 0.93/0.23 against
    0.90/0.30 at random-20 / random-32)."""
    gap_step_deg: float | None = None
    """Gap-seeking sub-goals: the detour heads `detour_m` along the direction nearest the
    target bearing (tried every this many degrees, out to +-`gap_max_deg`) whose corridor, as
    wide as the robot plus `gap_margin_m` a side, is free for `detour_m` (None: always the
    perpendicular rule above; it is also the fallback when no direction is free). See
    `_subgoal_for`."""
    gap_max_deg: float = 120.0
    gap_margin_m: float = CORRIDOR_MARGIN_M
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
        self._still_steps = None if self.config.still_s is None else round(self.config.still_s / self.config.dt_s)
        self._gap_offsets = None
        if self.config.gap_step_deg is not None:
            # nearest the target bearing first; at equal offset the right one first (keep right,
            # as traffic does: two robots that meet head-on pass each other on the same side)
            steps = np.arange(0.0, self.config.gap_max_deg + 1e-9, self.config.gap_step_deg)
            offsets = np.radians(np.concatenate([[0.0], np.ravel(np.column_stack([-steps[1:], steps[1:]]))]))
            offsets.setflags(write=False)
            self._gap_offsets = offsets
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
        self._turn = np.zeros(n)
        self._anchor = None  # where each robot stood when it last moved still_m (set at the first step)
        self._still = np.zeros(n, int)

    # The memory as arrays, whichever path keeps it (copies for one robot: read them, do not write).
    @property
    def best_m(self) -> np.ndarray:
        """(N,) best distance to the target since the last detour (inf: none yet)."""
        return np.array([self._one.best_m]) if self._one is not None else self._best_m

    @property
    def steps_without_progress(self) -> np.ndarray:
        return np.array([self._one.idle]) if self._one is not None else self._idle

    @property
    def steps_standing_still(self) -> np.ndarray:
        """(N,) steps since the robot last moved `still_m` (reset when that starts a detour)."""
        return np.array([self._one.still]) if self._one is not None else self._still.copy()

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

    @property
    def turning(self) -> np.ndarray:
        """(N,) the turn in place a robot is making towards its sub-goal: +1 (left), -1, 0 (none)."""
        return np.array([self._one.turn]) if self._one is not None else self._turn.copy()

    def turn_in_place(self, action: np.ndarray) -> np.ndarray:
        """(N, 2) normalized actions -> the same, with a turning robot's replaced by a turn in
        place at full rate. Call after `targets` in the same step.

        Why: a stalled robot is stalled because eq 9's two terms cancel, and they still cancel
        when the detour hands the target controller a sub-goal 90 degrees off: at lambda_s 6
        the avoidance's turn (0.4 x 6 x its output) matches the target's (random-32 seed 1012:
        a robot stood 40 s between three arrived ones, through five detours, its command
        (0.0, 0.0) each time). A turn in place cannot touch anything (the robot is round) and
        leaves the robot facing the open side, where eq 9 then drives it."""
        if self._one is not None:
            turn = self._one.turn
            return action if turn == 0.0 else np.array([[0.0, turn]])
        if not self._turn.any():
            return action
        out = np.array(action, dtype=float)
        turning = self._turn != 0.0
        out[turning, 0] = 0.0
        out[turning, 1] = self._turn[turning]
        return out

    def _turn_towards(self, px: float, py: float, yaw: float, sx: float, sy: float) -> float:
        """+1 / -1: the way to turn to face the sub-goal (sx, sy); 0.0 once it is within
        `turn_first_deg` of the heading. Both paths call this with Python floats."""
        tol = self.config.turn_first_deg
        if tol is None:
            return 0.0
        off = (float(np.arctan2(sy - py, sx - px)) - yaw + np.pi) % (2 * np.pi) - np.pi
        return 0.0 if abs(off) <= np.radians(tol) else (1.0 if off > 0 else -1.0)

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
        if self._still_steps is not None:
            if self._anchor is None:  # the first step anchors; standing still counts from the next
                self._anchor = pos.copy()
            else:
                moved = np.hypot(pos[:, 0] - self._anchor[:, 0], pos[:, 1] - self._anchor[:, 1]) > cfg.still_m
                self._anchor[moved] = pos[moved]
                self._still += 1
                self._still[moved] = 0
            # Standing still this long is a stall already: a robot that merely waits for a
            # neighbour to pass keeps moving a little, one whose eq 9 cancels does not.
            still = (self._still >= self._still_steps) & (self._left == 0)
            self._idle[still] = np.maximum(self._idle[still], self._window_steps)
            self._still[still] = 0
        if self._left.any():
            reached = (self._left > 0) & (np.hypot(*(self._subgoal - pos).T) < cfg.reach_m)
            self._left[reached] = 0
            self._turn[self._left == 0] = 0.0
            for i in np.flatnonzero(self._turn):
                self._turn[i] = self._turn_towards(pos[i, 0], pos[i, 1], float(obs.pose[i, 2]), *self._subgoal[i].tolist())
            self._left[self._turn != 0.0] += 1  # the turn does not use up the detour
            np.maximum(self._left - 1, 0, out=self._left)
        if self._idle.max() >= self._window_steps:
            stalled = self._idle >= self._window_steps
            for i in np.flatnonzero(stalled & (self._left == 0) & np.asarray(obs.active, bool)):
                sub = self._subgoal_for(pos[i, 0], pos[i, 1], goal[i, 0], goal[i, 1], float(obs.pose[i, 2]), obs.scan[i],
                                        float(obs.radius[i]), obs.range_max_m)
                self._subgoal[i] = sub
                self._left[i] = self._detour_steps
                self._detours[i] += 1
                self._turn[i] = self._turn_towards(pos[i, 0], pos[i, 1], float(obs.pose[i, 2]), *sub.tolist())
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
        if self._still_steps is not None:
            if m.anchor is None:
                m.anchor = (px, py)
            elif np.hypot(px - m.anchor[0], py - m.anchor[1]) > cfg.still_m:
                m.anchor, m.still = (px, py), 0
            else:
                m.still += 1
            if m.still >= self._still_steps and m.left == 0:
                m.idle, m.still = max(m.idle, self._window_steps), 0
        if m.left > 0:
            sx, sy = m.subgoal
            if np.hypot(sx - px, sy - py) < cfg.reach_m:
                m.left, m.turn = 0, 0.0
            else:
                if m.turn != 0.0:
                    m.turn = self._turn_towards(px, py, yaw, sx, sy)
                if m.turn == 0.0:  # the turn does not use up the detour
                    m.left -= 1
        if m.idle >= self._window_steps and m.left == 0 and bool(obs.active[0]):
            m.subgoal = tuple(self._subgoal_for(px, py, gx, gy, yaw, obs.scan[0], float(obs.radius[0]),
                                                obs.range_max_m).tolist())
            m.left = self._detour_steps
            m.detours += 1
            m.turn = self._turn_towards(px, py, yaw, *m.subgoal)
            m.idle = 0
            m.best_m = np.inf
        if m.left == 0:
            return np.asarray(obs.goal, float)  # read only, as in the batch path
        return np.array([m.subgoal])

    def _subgoal_for(self, px: float, py: float, gx: float, gy: float, yaw: float, scan: np.ndarray,
                     radius: float, range_max_m: float) -> np.ndarray:
        """(2,) a robot's detour sub-goal, `detour_m` from it. With gap seeking on, along the
        free corridor nearest the target bearing (why: a robot stalled in front of robots that
        have arrived faces a fence of them with gaps it fits through; the side rule sent it 90
        degrees off, back into the same stall, random-32 seed 1003). Otherwise, or when no
        corridor is free: perpendicular to the target bearing, on the side whose laser sector is
        more open. Both paths call this with the same floats and scan row."""
        cfg = self.config
        bearing = float(np.arctan2(gy - py, gx - px))
        scan = np.asarray(scan, float)
        if self._gap_offsets is not None:
            rel = (bearing - yaw) + self._gap_offsets
            k = rel.shape[0]
            free = corridor_clear(np.broadcast_to(scan, (k, scan.shape[0])), np.column_stack([np.cos(rel), np.sin(rel)]),
                                  np.full(k, cfg.detour_m), np.full(k, radius), cfg.gap_margin_m, range_max_m)
            if free.any():
                way = bearing + float(self._gap_offsets[int(np.argmax(free))])
                return np.array([px, py]) + cfg.detour_m * np.array([np.cos(way), np.sin(way)])
        left, right = bearing + np.pi / 2, bearing - np.pi / 2
        side = left if sector_clearance(scan, left - yaw, cfg.side_sector_rad) >= \
            sector_clearance(scan, right - yaw, cfg.side_sector_rad) else right
        return np.array([px, py]) + cfg.detour_m * np.array([np.cos(side), np.sin(side)])


class _OneRobot:
    """One robot's stall memory as Python numbers (see `StallRecovery`)."""

    __slots__ = ("best_m", "idle", "left", "subgoal", "detours", "turn", "anchor", "still")

    def __init__(self):
        self.best_m = np.inf
        self.idle = 0
        self.left = 0
        self.subgoal = (0.0, 0.0)
        self.detours = 0
        self.turn = 0.0
        self.anchor = None
        self.still = 0


def sector_clearance(scan_m: np.ndarray, bearing_rad: float, half_width_rad: float) -> float:
    """Nearest return of a scan (beam 0 ahead, counter-clockwise, evenly over 360 degrees)
    within +-half_width of a bearing in the robot frame."""
    beams = scan_m.shape[0]
    centre = int(np.round((bearing_rad % (2 * np.pi)) / (2 * np.pi) * beams)) % beams
    half = int(np.round(half_width_rad / (2 * np.pi) * beams))
    return float(scan_m[np.arange(centre - half, centre + half + 1) % beams].min())
