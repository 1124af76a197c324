"""ROS 2 sensor data to what the policy expects, and its commands to a robot's limits (numpy only).

The policy was trained on a 360-beam laser (beam 0 straight ahead, counter-clockwise, 0.12-3.5 m,
a beam that sees nothing reads 3.5) at a 0.1 s control period with limits of 1 m/s and 1 rad/s
(`hnrn_core.config`). Real robots differ; this module is the translation, with no ROS import so
that it is testable anywhere:

- `clean_ranges`: the no-return conventions of real drivers to the policy's. LDS-01
  (TurtleBot3) sends 0.0 for no return; REP 117 sends +inf for no return, -inf for too close and
  NaN for an invalid reading. No return, NaN and anything beyond the driver's `range_max` read the
  policy's maximum; -inf and readings between 0 and the driver's `range_min` read the policy's
  minimum (something is there, too close to measure).
- `resample`: any beam count, angle range and direction (clockwise scanners have a negative
  increment) to the policy's beams: the nearest reading for each policy beam, and the nearest
  return within a policy beam's width when the scanner is denser; angles the scanner does not
  cover read no return.
- `reproject`: a scan taken at one pose as seen from another (see `services/ros2_drive.py`: the
  LDS-01's 5 scans/s feed a 10 Hz policy, the latest scan moved to the pose odometry gives now).
- `scale_command`: one factor on both speeds, so that both are within the robot's limits and
  the path's curvature (v / w) is the one the policy asked for.
"""

from __future__ import annotations

import math

import numpy as np

from hnrn_core.config import LidarConfig, WorldConfig

POLICY_BEAMS = LidarConfig().n_beams
POLICY_RANGE_MIN_M = LidarConfig().range_min_m
POLICY_RANGE_MAX_M = LidarConfig().range_max_m
POLICY_V_MAX_MPS = WorldConfig().v_max_mps
POLICY_W_MAX_RPS = WorldConfig().w_max_rps
POLICY_DT_S = WorldConfig().dt_s

BURGER_V_MAX_MPS = 0.22
"""TurtleBot3 Burger's forward speed limit."""
BURGER_W_MAX_RPS = 2.84
"""TurtleBot3 Burger's turn rate limit."""
BURGER_RADIUS_M = 0.105
"""TurtleBot3 Burger's footprint radius (the radius Nav2's burger configuration uses, plus 5 mm)."""
BURGER_SCAN_Z_M = 0.172
"""Height of the Burger's LDS-01 above base_footprint."""


def clean_ranges(ranges, range_min_m: float, range_max_m: float,
                 out_min_m: float = POLICY_RANGE_MIN_M, out_max_m: float = POLICY_RANGE_MAX_M) -> np.ndarray:
    """A driver's ranges (any of the conventions above) as float64 in [out_min_m, out_max_m]."""
    r = np.asarray(ranges, dtype=np.float64).reshape(-1)
    lo = range_min_m if math.isfinite(range_min_m) and range_min_m > 0 else 0.0
    hi = range_max_m if math.isfinite(range_max_m) and range_max_m > 0 else np.inf
    if r.size:
        least, most = r.min(), r.max()  # NaN in the scan: NaN here, and the full path below
        if least > 0.0 and least >= lo and most <= hi:
            # every beam a return within the driver's range (+inf clips to out_max_m as "none"
            # does): the clip is all; each numpy call costs ~10 us on the cold caches a scan meets
            return np.clip(r, out_min_m, out_max_m)
    out = np.clip(r, out_min_m, out_max_m)
    with np.errstate(invalid="ignore"):
        too_close = (r == -np.inf) | ((r > 0.0) & (r < lo))
        none = ~np.isfinite(r) | (r == 0.0) | (r > hi)
    out[none] = out_max_m
    out[too_close] = out_min_m
    return out


def resample(ranges: np.ndarray, angle_min: float, angle_increment: float, n_out: int = POLICY_BEAMS,
             no_return_m: float = POLICY_RANGE_MAX_M) -> np.ndarray:
    """Cleaned ranges (see `clean_ranges`) at angles `angle_min + k * angle_increment` to `n_out`
    beams at `2 pi j / n_out`, counter-clockwise from straight ahead."""
    r = np.asarray(ranges, dtype=np.float64).reshape(-1)
    n_in = r.size
    if n_in == 0:
        return np.full(n_out, no_return_m)
    step = 2.0 * math.pi / n_out
    if angle_increment == 0.0 or not math.isfinite(angle_increment) or not math.isfinite(angle_min):
        if n_in == n_out:
            return r.copy()
        raise ValueError(f"scan with angle_increment {angle_increment} and {n_in} beams cannot be placed")
    if n_in == n_out and abs(angle_increment - step) < 1e-9 and abs(math.remainder(angle_min, 2 * math.pi)) < 1e-9:
        return r.copy()  # already the policy's layout (LDS-01)
    span = abs(angle_increment) * n_in
    full = span >= 2.0 * math.pi - abs(angle_increment) * 0.5
    target = step * np.arange(n_out)
    # index of the nearest input beam for every output angle
    rel = np.mod(target - angle_min, 2.0 * math.pi) if angle_increment > 0 else np.mod(angle_min - target, 2.0 * math.pi)
    k = np.rint(rel / abs(angle_increment)).astype(np.int64)
    if full:
        out = r[np.mod(k, n_in)]
    else:
        # a beam past the last input one may still be nearer the first (the gap wraps round)
        gap_back = 2.0 * math.pi - rel
        covered = (k <= n_in - 1) | (gap_back <= 0.5 * abs(angle_increment))
        out = np.full(n_out, no_return_m)
        kk = np.where(k <= n_in - 1, k, 0)
        out[covered] = r[kk[covered]]
    if abs(angle_increment) < step:
        # denser than the policy: the nearest return within each output beam's width counts
        angles = angle_min + angle_increment * np.arange(n_in)
        j = np.mod(np.rint(angles / step).astype(np.int64), n_out)
        np.minimum.at(out, j, r)
    return out


def policy_scan(ranges, angle_min: float, angle_increment: float, range_min_m: float, range_max_m: float) -> np.ndarray:
    """A driver's scan as the policy's beams: `clean_ranges`, then `resample`."""
    return resample(clean_ranges(ranges, range_min_m, range_max_m), angle_min, angle_increment)


def relative_pose(a: tuple[float, float, float], b: tuple[float, float, float]) -> tuple[float, float, float]:
    """Pose b in the frame of pose a (both x, y, yaw in one frame)."""
    dx, dy = b[0] - a[0], b[1] - a[1]
    c, s = math.cos(a[2]), math.sin(a[2])
    return c * dx + s * dy, -s * dx + c * dy, math.remainder(b[2] - a[2], 2.0 * math.pi)


def propagate(pose: tuple[float, float, float], v_mps: float, w_rps: float, dt_s: float) -> tuple[float, float, float]:
    """A unicycle's pose after `dt_s` at constant (v, w) (exact arcs; odometry between messages)."""
    x, y, yaw = pose
    if abs(w_rps) < 1e-9:
        return x + v_mps * dt_s * math.cos(yaw), y + v_mps * dt_s * math.sin(yaw), yaw
    yaw1 = yaw + w_rps * dt_s
    radius = v_mps / w_rps
    return (x + radius * (math.sin(yaw1) - math.sin(yaw)), y - radius * (math.cos(yaw1) - math.cos(yaw)),
            math.remainder(yaw1, 2.0 * math.pi))


ODOMETRY_HORIZON_S = 0.5
"""The longest an odometry message is advanced by its own twist (`pose_at`); older odometry is
stale anyway (the drive stops the robot)."""


def pose_at(received_s: float, pose: tuple[float, float, float], v_mps: float, w_rps: float,
            t_s: float) -> tuple[float, float, float]:
    """The pose odometry received at `received_s` gives at `t_s` (same clock): its pose advanced by
    its own twist for the time between, clamped to [0, ODOMETRY_HORIZON_S]."""
    return propagate(pose, v_mps, w_rps, min(max(t_s - received_s, 0.0), ODOMETRY_HORIZON_S))


def reproject(ranges: np.ndarray, moved: tuple[float, float, float], no_return_m: float = POLICY_RANGE_MAX_M,
              min_m: float = POLICY_RANGE_MIN_M) -> np.ndarray:
    """A policy-layout scan taken at pose A as seen from pose B, `moved` = B in A's frame.

    Every return is moved into B's frame and binned by its new bearing (the nearest return of a
    beam wins); a beam that no return lands in keeps the reading of the same world direction from
    A (a rotation of the scan), which is right for no-return beams and close for the rest."""
    r = np.asarray(ranges, dtype=np.float64).reshape(-1)
    n = r.size
    dx, dy, dyaw = moved
    step = 2.0 * math.pi / n
    shift = dyaw / step
    # rotation only: beam j of B looks along A's bearing j*step + dyaw
    src = np.arange(n) + shift
    lo = np.floor(src).astype(np.int64)
    frac = src - lo
    a, b = r[np.mod(lo, n)], r[np.mod(lo + 1, n)]
    out = np.where(frac < 0.5, a, b).copy()
    if abs(dx) < 1e-6 and abs(dy) < 1e-6:
        return out
    hit = r < no_return_m
    theta = step * np.flatnonzero(hit)
    px, py = r[hit] * np.cos(theta) - dx, r[hit] * np.sin(theta) - dy
    c, s = math.cos(dyaw), math.sin(dyaw)
    qx, qy = c * px + s * py, -s * px + c * py
    dist = np.clip(np.hypot(qx, qy), min_m, no_return_m)
    j = np.mod(np.rint(np.arctan2(qy, qx) / step).astype(np.int64), n)
    # beams whose return moved away are overwritten by the moved returns, not only lowered
    landed = np.full(n, np.inf)
    np.minimum.at(landed, j, dist)
    got = np.isfinite(landed)
    out[got] = landed[got]
    return out


def scale_command(v_mps: float, w_rps: float, v_max_mps: float, w_max_rps: float) -> tuple[float, float]:
    """(v, w) times the largest factor <= 1 that brings both within the limits: the curvature kept.
    NaN or infinite input is a stop."""
    if not (math.isfinite(v_mps) and math.isfinite(w_rps)):
        return 0.0, 0.0
    k = 1.0
    if abs(v_mps) > v_max_mps:
        k = min(k, v_max_mps / abs(v_mps))
    if abs(w_rps) > w_max_rps:
        k = min(k, w_max_rps / abs(w_rps))
    return v_mps * k, w_rps * k


def yaw_of(qx: float, qy: float, qz: float, qw: float) -> float:
    """Yaw of a quaternion (any tilt)."""
    return math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
