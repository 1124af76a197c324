"""The 2D laser for every robot at once: the hot path of the world.

The kernel is compiled with numba and visits, for each robot, only the beams whose direction
can meet a shape (its angular span seen from the robot, plus one beam of margin), so a
32-robot x 360-beam scan costs a few thousand exact ray tests instead of the ~400 k a
brute-force cast would. `brute_force_scans` is the plain reference the tests compare against.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

TWO_PI = 2.0 * math.pi
PARALLEL_SIN = 1e-12
"""A beam within this sine of a segment's direction runs along it and does not hit it."""


@njit(cache=True, inline="always")
def _ray_circle(ox, oy, ux, uy, cx, cy, r):
    """Smallest t >= 0 with |o + t u - c| = r (u a unit vector), or inf."""
    dx = cx - ox
    dy = cy - oy
    b = dx * ux + dy * uy
    c = dx * dx + dy * dy - r * r
    disc = b * b - c
    if disc < 0.0:
        return np.inf
    sq = math.sqrt(disc)
    t = b - sq
    if t >= 0.0:
        return t
    t = b + sq
    if t >= 0.0:
        return t
    return np.inf


@njit(cache=True, inline="always")
def _ray_segment(ox, oy, ux, uy, x1, y1, x2, y2):
    """Smallest t >= 0 where the ray o + t u meets segment (x1,y1)-(x2,y2), or inf."""
    ex = x2 - x1
    ey = y2 - y1
    den = ux * ey - uy * ex
    if abs(den) <= PARALLEL_SIN * math.sqrt(ex * ex + ey * ey):
        return np.inf  # (nearly) parallel: t would be a ratio of rounding errors
    wx = x1 - ox
    wy = y1 - oy
    t = (wx * ey - wy * ex) / den
    s = (wx * uy - wy * ux) / den
    if t >= 0.0 and -1e-12 <= s <= 1.0 + 1e-12:
        return t
    return np.inf


@njit(cache=True)
def _beam_window(start_angle, span, yaw, n_beams):
    """First beam index and count of beams whose angle lies in [start, start+span] (+1 margin)."""
    step = TWO_PI / n_beams
    k0 = int(math.floor((start_angle - yaw) / step)) - 1
    k1 = int(math.ceil((start_angle + span - yaw) / step)) + 1
    count = k1 - k0 + 1
    if count > n_beams:
        count = n_beams
    return k0, count


@njit(cache=True)
def cast_scans(px, py, yaw, radius, cast_mask, circles, segments, n_beams, range_min, range_max, out):
    """Laser scans of every robot i with cast_mask[i], written into out (N, n_beams).

    Beam k of robot i points at yaw[i] + 2 pi k / n_beams (k = 0 straight ahead, counter-
    clockwise) from the robot's centre. Hits: other robots (circles of their radius), static
    circles (M, 3), and segments (S, 4) (arena walls, box edges). A beam that hits nothing reads
    range_max; a hit nearer than range_min reads range_min.
    """
    n = px.shape[0]
    step = TWO_PI / n_beams
    cos_tab = np.empty(n_beams)
    sin_tab = np.empty(n_beams)
    for i in range(n):
        if not cast_mask[i]:
            continue
        ox = px[i]
        oy = py[i]
        for k in range(n_beams):
            a = yaw[i] + step * k
            cos_tab[k] = math.cos(a)
            sin_tab[k] = math.sin(a)
            out[i, k] = range_max
        total = n + circles.shape[0]
        for j in range(total):
            if j < n:
                if j == i:
                    continue
                cx = px[j]
                cy = py[j]
                r = radius[j]
            else:
                cx = circles[j - n, 0]
                cy = circles[j - n, 1]
                r = circles[j - n, 2]
            dx = cx - ox
            dy = cy - oy
            d = math.sqrt(dx * dx + dy * dy)
            if d - r > range_max:
                continue
            if d <= r:
                k0 = 0
                count = n_beams
            else:
                half = math.asin(r / d)
                k0, count = _beam_window(math.atan2(dy, dx) - half, 2.0 * half, yaw[i], n_beams)
            for m in range(count):
                k = (k0 + m) % n_beams
                t = _ray_circle(ox, oy, cos_tab[k], sin_tab[k], cx, cy, r)
                if t < out[i, k]:
                    out[i, k] = t
        for s in range(segments.shape[0]):
            x1 = segments[s, 0]
            y1 = segments[s, 1]
            x2 = segments[s, 2]
            y2 = segments[s, 3]
            # cull segments entirely out of range: distance from o to the segment
            ex = x2 - x1
            ey = y2 - y1
            ll = ex * ex + ey * ey
            u = ((ox - x1) * ex + (oy - y1) * ey) / ll if ll > 0.0 else 0.0
            u = min(1.0, max(0.0, u))
            qx = x1 + u * ex - ox
            qy = y1 + u * ey - oy
            dist = math.sqrt(qx * qx + qy * qy)
            if dist > range_max:
                continue
            a1 = math.atan2(y1 - oy, x1 - ox)
            a2 = math.atan2(y2 - oy, x2 - ox)
            span = (a2 - a1 + math.pi) % TWO_PI - math.pi
            if span < 0.0:
                a1 = a2
                span = -span
            if dist <= 1e-9 or span >= math.pi - 1e-9:
                # the robot's centre is on the segment (or an end of it, where atan2 means
                # nothing): every beam can meet it at t = 0
                k0 = 0
                count = n_beams
            else:
                k0, count = _beam_window(a1, span, yaw[i], n_beams)
            for m in range(count):
                k = (k0 + m) % n_beams
                t = _ray_segment(ox, oy, cos_tab[k], sin_tab[k], x1, y1, x2, y2)
                if t < out[i, k]:
                    out[i, k] = t
        for k in range(n_beams):
            if out[i, k] < range_min:
                out[i, k] = range_min
    return out


def brute_force_scans(px, py, yaw, radius, circles, segments, n_beams, range_min, range_max):
    """Reference cast: every beam against every shape in plain numpy. For tests only."""
    px, py, yaw, radius = (np.asarray(a, dtype=np.float64) for a in (px, py, yaw, radius))
    n = px.shape[0]
    ang = yaw[:, None] + (TWO_PI / n_beams) * np.arange(n_beams)[None, :]  # the kernel's own arithmetic
    ux, uy = np.cos(ang), np.sin(ang)
    best = np.full((n, n_beams), np.inf)
    shapes = [(px[j], py[j], radius[j], j) for j in range(n)]
    shapes += [(c[0], c[1], c[2], -1) for c in np.asarray(circles).reshape(-1, 3)]
    for cx, cy, r, owner in shapes:
        dx, dy = cx - px[:, None], cy - py[:, None]
        b = dx * ux + dy * uy
        c = dx * dx + dy * dy - r * r
        disc = b * b - c
        sq = np.sqrt(np.where(disc >= 0, disc, 0.0))
        t1, t2 = b - sq, b + sq
        t = np.where(t1 >= 0, t1, np.where(t2 >= 0, t2, np.inf))
        t = np.where(disc >= 0, t, np.inf)
        if owner >= 0:
            t[owner] = np.inf
        best = np.minimum(best, t)
    for x1, y1, x2, y2 in np.asarray(segments).reshape(-1, 4):
        ex, ey = x2 - x1, y2 - y1
        den = ux * ey - uy * ex
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            wx, wy = x1 - px[:, None], y1 - py[:, None]
            t = (wx * ey - wy * ex) / den
            s = (wx * uy - wy * ux) / den
        ok = (np.abs(den) > PARALLEL_SIN * np.hypot(ex, ey)) & (t >= 0) & (s >= -1e-12) & (s <= 1 + 1e-12)
        best = np.minimum(best, np.where(ok, t, np.inf))
    return np.clip(best, range_min, range_max)
