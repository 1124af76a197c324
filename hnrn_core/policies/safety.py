"""Speed guard after eq 9: a robot does not back into what its laser sees behind it, and does
not drive on at full speed with something right beside it.

Why it exists.
- Reverse. The target controller (eqs 6-8) drives backwards when the target is behind
  (v = cos(angle) < 0), and the avoidance mostly answers what is ahead: its push away from
  something behind is weighted by 0.4 lambda_s and loses to the target's -1 whenever
  lambda_s <= 2. With the stall recovery on, every collision of the shipped `hnrn` in random-20
  seeds 0-35 (11 of 11) was such a robot reversing into a robot that had arrived, at 145-180
  degrees behind it.
- Beside. In dense symmetric crowds (circle-16, hetero-16) the collisions of `hnrn-plus` were
  sideswipes: two robots at 70-95 degrees to each other, both at full speed and both turning
  away at full rate, too late: the turn needs time, and the forward speed closes the gap first.

What it does (ours; the ablation `hnrn-paper` has no guard). The backward speed is limited by
the free space behind (the nearest return within +-`rear_half_width_deg` of straight back,
minus the robot's radius and `rear_margin_m`: full reverse from `rear_ramp_m` of free space on,
none at zero). The forward speed is limited the same way by the free space beside (returns
between `side_from_deg` and `side_to_deg` off the heading, on either side). Turning is never
touched, so a guarded robot can always turn away.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np


@lru_cache(maxsize=16)
def _sector_beams(beams: int, sectors: tuple[tuple[float, float], ...]) -> np.ndarray:
    """Sorted beam indices whose directions (degrees, beam k at k * 360 / beams) lie in any of
    the closed sectors. Cached: an agent guards one scan layout every step, and building the
    index each call cost more than the guard itself."""
    step = 360.0 / beams
    idx = [np.round(np.arange(lo, hi + 1e-9, step) / step).astype(int) % beams for lo, hi in sectors]
    # sorted(set()) rather than np.unique: numpy 2's unique imports numpy.ma on first use (9 ms
    # of CPU and a round of garbage collections in an agent's first step)
    out = np.array(sorted(set(np.concatenate(idx).tolist())), dtype=np.int64)
    out.setflags(write=False)
    return out


@dataclass(frozen=True)
class SpeedGuard:
    rear_half_width_deg: float = 60.0
    """+-45 degrees left collisions at 0.6 % of robots in random-32 (seeds 1000+, 20 episodes);
    60 had none."""
    rear_margin_m: float = 0.1
    rear_ramp_m: float = 0.3
    side: bool = True
    """Limit the forward speed by the side clearance too (False: the reverse guard alone; the
    factories turn it on for `hnrn-plus` only, see `make_hnrn_plus`)."""
    side_from_deg: float = 45.0
    side_to_deg: float = 135.0
    side_margin_m: float = 0.0
    side_ramp_m: float = 0.2
    """hnrn-plus on seeds 1000+ (circle-16 / hetero-16 / random-20 / random-32, 20-30 episodes):
    success 0.30/0.15/0.93/0.70 without the side limit, 0.95/0.65/0.97/0.80 with it; a 0.3 m
    ramp with 0.05 m margin, and a 60-120 degree sector, did worse on hetero-16."""

    front: bool = False
    """Limit the forward speed so that no laser return ahead comes within the robot's radius +
    `front_margin_m` during the step (`front_limit`). Off in the paper's hierarchy."""
    front_margin_m: float = 0.12
    """Clearance the front limit keeps straight ahead: one step of a neighbour driving at 1 m/s
    (0.1 m) plus a little, so two robots closing in on each other within one step still do not
    touch."""
    front_margin_beside_m: float = 0.02
    """Clearance kept from a return straight beside; in between, the margin follows the cosine
    of the return's bearing. Why: what is ahead closes in at both robots' speeds, what is beside
    only at the little the step turns towards it, and a full margin beside stops robots that
    pass each other close, as crowds do."""

    def front_limit(self, scan_m: np.ndarray, radius_m: np.ndarray, dt_s: float = 0.1, v_max_mps: float = 1.0) -> np.ndarray:
        """(N,) the largest normalized forward speed after which every return of the forward half
        (beam directions within +-90 degrees of the heading) stays at least R = radius + margin(b)
        from the robot's centre: for a return at range d and bearing b, straight travel s is
        allowed while (d cos b - s)^2 + (d sin b)^2 >= R^2. A return already nearer than R stops
        forward travel. Driving straight over one step stands for the step's arc."""
        scan = np.asarray(scan_m, float)
        cb, sb, idx = _front_geometry(scan.shape[1])
        d = scan[:, idx]
        R = (np.asarray(radius_m, float).reshape(-1, 1) + self.front_margin_beside_m
             + (self.front_margin_m - self.front_margin_beside_m) * cb)
        along, off = d * cb, np.abs(d * sb)
        beside = off >= R
        s = along - np.sqrt(np.maximum(R * R - off * off, 0.0))
        s = np.where(beside, np.inf, np.maximum(s, 0.0))
        return np.clip(s.min(axis=1) / (dt_s * v_max_mps), 0.0, 1.0)

    def rear_beams(self, beams: int) -> np.ndarray:
        """Beam indices of the rear sector for a scan of `beams` beams (beam 0 ahead, ccw)."""
        return _sector_beams(beams, ((180.0 - self.rear_half_width_deg, 180.0 + self.rear_half_width_deg),))

    def side_beams(self, beams: int) -> np.ndarray:
        """Beam indices beside the robot, on either side."""
        return _sector_beams(beams, ((self.side_from_deg, self.side_to_deg),
                                     (360.0 - self.side_to_deg, 360.0 - self.side_from_deg)))

    def rear_clearance(self, scan_m: np.ndarray) -> np.ndarray:
        """(N,) nearest return within the rear sector of (N, beams) scans."""
        return scan_m[:, self.rear_beams(scan_m.shape[1])].min(axis=1)

    def side_clearance(self, scan_m: np.ndarray) -> np.ndarray:
        """(N,) nearest return beside the robot, on either side."""
        return scan_m[:, self.side_beams(scan_m.shape[1])].min(axis=1)

    def __call__(self, action: np.ndarray, scan_m: np.ndarray, radius_m: np.ndarray) -> np.ndarray:
        """(N, 2) normalized (v_x, v_z) -> the same with v_x bounded by the free space."""
        scan = np.asarray(scan_m, float)
        if scan.ndim == 2 and scan.shape[0] == 1:
            return self._one(action, scan, radius_m)
        radius = np.asarray(radius_m, float)
        out = np.array(action, dtype=float)
        rear_free = self.rear_clearance(scan) - radius - self.rear_margin_m
        np.maximum(out[:, 0], -np.clip(rear_free / self.rear_ramp_m, 0.0, 1.0), out=out[:, 0])
        if self.side:
            side_free = self.side_clearance(scan) - radius - self.side_margin_m
            np.minimum(out[:, 0], np.clip(side_free / self.side_ramp_m, 0.0, 1.0), out=out[:, 0])
        if self.front:  # its bound is >= 0, the rear one's <= 0, so the order is free
            np.minimum(out[:, 0], self.front_limit(scan, radius_m), out=out[:, 0])
        return out

    def _one(self, action: np.ndarray, scan: np.ndarray, radius_m) -> np.ndarray:
        """`__call__` for one robot (an agent process, every step): the same operations on
        Python floats, a gather and a reduction per sector instead of about a dozen numpy
        calls on (1,) arrays. Equal to the batch path for finite scans (decode refuses others):
        the sector minimum is numpy's, IEEE subtraction, division and comparison of floats are
        numpy's elementwise ones, and ties go as in np.maximum / np.minimum / np.clip (the second
        argument of maximum and minimum, x itself for clip: signed zeros come out the same).
        The front limit likewise (`_front_one`). tests/core/test_one_robot_path.py and
        tests/core/test_front_guard.py compare the two bit for bit."""
        row = scan[0]
        (v, w), = np.asarray(action, float).tolist()
        (radius,) = np.asarray(radius_m, float).reshape(1).tolist()
        rear = float(np.minimum.reduce(row.take(self.rear_beams(row.shape[0])))) - radius - self.rear_margin_m
        limit = -_clip01(rear / self.rear_ramp_m)
        if not (v > limit or v != v):  # np.maximum(v, limit): v only if greater (or NaN)
            v = limit
        if self.side:
            side = float(np.minimum.reduce(row.take(self.side_beams(row.shape[0])))) - radius - self.side_margin_m
            limit = _clip01(side / self.side_ramp_m)
            if not (v < limit or v != v):  # np.minimum(v, limit)
                v = limit
        if self.front:
            limit = self._front_one(row, radius)
            if not (v < limit or v != v):
                v = limit
        return np.array([[v, w]])

    def _front_one(self, row: np.ndarray, radius: float, dt_s: float = 0.1, v_max_mps: float = 1.0) -> float:
        """`front_limit` of one scan row: the same elementwise operations in the same order on
        the forward half's beams, the radius term cached per radius (an agent's never changes)
        and the intermediate arrays reused, about half the numpy calls (cold in an agent, each
        costs several microseconds); the minimum and the clip as `_one` takes them."""
        cb, sb, idx = _front_geometry(row.shape[0])
        R, R2 = _front_radius(radius, self.front_margin_beside_m, self.front_margin_m, row.shape[0])
        d = row.take(idx)
        along = d * cb
        off = np.multiply(d, sb, out=d)
        np.abs(off, out=off)
        beside = off >= R
        t = off * off
        np.subtract(R2, t, out=t)
        np.maximum(t, 0.0, out=t)
        np.sqrt(t, out=t)
        s = np.subtract(along, t, out=along)
        np.maximum(s, 0.0, out=s)
        np.copyto(s, np.inf, where=beside)
        return _clip01(float(np.minimum.reduce(s)) / (dt_s * v_max_mps))


@lru_cache(maxsize=16)
def _front_radius(radius: float, margin_beside_m: float, margin_m: float, beams: int) -> tuple[np.ndarray, np.ndarray]:
    """`front_limit`'s R (radius + the bearing's margin) over the forward half's beams, and R * R,
    for one robot: the batch expression on a (1, 1) radius, so the same values."""
    cb = _front_geometry(beams)[0]
    R = (np.array([[radius]]) + margin_beside_m + (margin_m - margin_beside_m) * cb).reshape(-1)
    R2 = R * R
    R.setflags(write=False)
    R2.setflags(write=False)
    return R, R2


@lru_cache(maxsize=8)
def _front_geometry(beams: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """cos and sin of the forward half's beam directions and their indices (beam 0 ahead, ccw)."""
    idx = _sector_beams(beams, ((0.0, 89.0), (271.0, 359.0)))
    a = idx * (2.0 * np.pi / beams)
    cb, sb = np.cos(a), np.sin(a)
    cb.setflags(write=False)
    sb.setflags(write=False)
    return cb, sb, idx


def _clip01(x: float) -> float:
    """np.clip(x, 0, 1) for a float (NaN and -0.0 stay what they are, as in numpy)."""
    return 0.0 if x < 0.0 else (1.0 if x > 1.0 else x)
