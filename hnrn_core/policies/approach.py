"""Clear approach: a robot whose straight way to its target is free drives to it.

Why it exists. The HMM's lambda_s ranks how cluttered the scan is, not whether the clutter is in
the way. In random-32 most failed episodes end with one or two robots that never arrive because
their target lies among robots that arrived before them, 1.0-1.3 m from it (traces of
seeds 1000+): the scan there is cluttered, lambda_s sits at its cap, and the avoidance (weighted
0.4 x lambda_s) brakes and turns the robot away from gaps it fits through, detour after detour.

What it does (ours; `hnrn-paper` has none of the additions). When the point the target
controller steers to (the target, or a stall detour's sub-goal) is within `within_m`, and no
laser return lies in the corridor the robot would sweep on its way there (the return's offset
from the straight line under the robot's radius + `margin_m`, between the robot and
`radius` past the point), lambda_s is lowered to `lambda_s` (1: the paper's "open space" rank,
the target term weighs 2.5x the avoidance's). The corridor is checked against the scan only, so
an agent decides from its own laser as the in-process batch does. Only returns inside the
laser's range count: `within_m` stays under the range (3.5 m), so a corridor the laser cannot
see the end of is never called clear.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np


CORRIDOR_MARGIN_M = 0.1
"""How much wider than the robot, on each side, a corridor must be free to count as clear: for
the clear approach and for the stall recovery's gap-seeking sub-goals alike. They must agree:
a detour along a corridor the approach does not call clear is driven at the HMM's lambda_s, and
the actor brakes in it (random-32 seeds 1000-1099: gap margin 0.05 with approach margin 0.1,
success 0.54; both 0.1, 0.98)."""


@lru_cache(maxsize=8)
def _beam_directions(beams: int) -> tuple[np.ndarray, np.ndarray]:
    """cos and sin of each beam's direction in the robot frame (beam k at k * 360 / beams, ccw)."""
    a = np.arange(beams) * (2.0 * np.pi / beams)
    c, s = np.cos(a), np.sin(a)
    c.setflags(write=False)
    s.setflags(write=False)
    return c, s


def corridor_clear(scan_m: np.ndarray, heading: np.ndarray, length_m: np.ndarray, radius_m: np.ndarray,
                   margin_m: float, range_max_m: float) -> np.ndarray:
    """(K,) True where no laser return lies in the corridor a robot would sweep driving straight
    `length_m` along `heading`: a return closer than radius + `margin_m` to the line, between
    the robot and `radius` past the end. Only returns inside the laser's range count.

    scan_m (K, beams), each row a scan (rows may repeat one scan for several headings);
    heading (K, 2) cos and sin of the direction in the robot frame; length_m, radius_m (K,)."""
    scan = np.asarray(scan_m, float)
    cb, sb = _beam_directions(scan.shape[1])
    c = heading[:, 0:1]
    s = heading[:, 1:2]
    # each return in the frame of the way: along it, and off it
    along = scan * (cb * c + sb * s)
    off = scan * (sb * c - cb * s)
    radius = np.asarray(radius_m, float).reshape(-1, 1)
    length = np.asarray(length_m, float).reshape(-1, 1)
    in_way = (along > 0.0) & (along < length + radius) & (np.abs(off) < radius + margin_m) & (scan < range_max_m)
    return ~in_way.any(axis=1)


@dataclass(frozen=True)
class ClearApproach:
    within_m: float = 3.0
    """Only a steering point this close is approached straight (below the laser's 3.5 m range)."""
    margin_m: float = CORRIDOR_MARGIN_M
    """Clearance beyond the robot's radius that the swept corridor must have on each side."""
    lambda_s: float = 1.0
    """What lambda_s becomes on a clear approach (never raised: min with the HMM's)."""

    def clear(self, scan_m: np.ndarray, heading: np.ndarray, distance_m: np.ndarray, radius_m: np.ndarray,
              range_max_m: float) -> np.ndarray:
        """(N,) True where the steering point is within `within_m` and the straight corridor to
        it is free. heading (N, 2): cos and sin of its bearing in the robot frame (the target
        controller's output, eqs 6-8); distance_m (N,) to it."""
        dist = np.asarray(distance_m, float)
        free = corridor_clear(scan_m, heading, dist, radius_m, self.margin_m, range_max_m)
        return (dist < self.within_m) & free

    def __call__(self, hazard: np.ndarray, scan_m: np.ndarray, heading: np.ndarray, distance_m: np.ndarray,
                 radius_m: np.ndarray, range_max_m: float) -> np.ndarray:
        """(N,) lambda_s with a clear approach's lowered to `lambda_s`."""
        near = np.asarray(distance_m, float) < self.within_m
        # the usual cases, far from the target or in open space already: skip the corridor
        if not (near & (np.asarray(hazard) > self.lambda_s)).any():
            return hazard
        clear = self.clear(scan_m, heading, distance_m, radius_m, range_max_m)
        return np.where(clear, np.minimum(hazard, self.lambda_s), hazard)
