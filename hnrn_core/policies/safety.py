"""Reverse guard: a robot does not back into what its laser sees behind it.

Why it exists. The target controller (eqs 6-8) drives backwards when the target is behind
(v = cos(angle) < 0), and the avoidance mostly answers what is ahead: its push away from
something behind is weighted by 0.4 lambda_s and loses to the target's -1 whenever lambda_s <= 2.
With the stall recovery on, every collision of the shipped `hnrn` in random-20 seeds 0-35 (11 of
11) was such a robot reversing into a robot that had arrived, at 145-180 degrees behind it.

What it does (our addition; the ablation `hnrn-paper` has no guard). After eq 9, the backward
speed is limited by the free space behind: the nearest return within +-`half_width_deg` of
straight back, minus the robot's radius and a margin, allows full reverse from `ramp_m` of free
space on and none at zero. Forward motion and turning are not touched.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ReverseGuard:
    half_width_deg: float = 60.0
    """The rear sector: +-60 degrees. 45 left collisions at 0.6 % of robots in random-32 (seeds
    1000+, 20 episodes); 60 had none."""
    margin_m: float = 0.1
    ramp_m: float = 0.3

    def rear_clearance(self, scan_m: np.ndarray) -> np.ndarray:
        """(N,) nearest return within the rear sector of (N, beams) scans (beam 0 ahead, ccw)."""
        beams = scan_m.shape[1]
        half = int(round(self.half_width_deg / 360.0 * beams))
        return scan_m[:, beams // 2 - half: beams // 2 + half + 1].min(axis=1)

    def __call__(self, action: np.ndarray, scan_m: np.ndarray, radius_m: np.ndarray) -> np.ndarray:
        """(N, 2) normalized (v_x, v_z) -> the same with v_x >= -(free space behind / ramp)."""
        free = self.rear_clearance(np.asarray(scan_m, float)) - np.asarray(radius_m, float) - self.margin_m
        out = np.array(action, dtype=float)
        np.maximum(out[:, 0], -np.clip(free / self.ramp_m, 0.0, 1.0), out=out[:, 0])
        return out
