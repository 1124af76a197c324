"""Plane geometry on float64 arrays: angles, box corners and edges, point-to-box distances.

Pure numpy and cheap to import (agent processes use it); the numba laser kernel is in `lidar`.
"""

from __future__ import annotations

import math

import numpy as np

TWO_PI = 2.0 * math.pi


def wrap_angle(angle):
    """Wrap an angle (scalar or array, radians) to [-pi, pi)."""
    return (np.asarray(angle) + math.pi) % TWO_PI - math.pi


def box_corners(boxes: np.ndarray) -> np.ndarray:
    """Corners (K, 4, 2), counter-clockwise, of boxes given as (cx, cy, half_w, half_h, angle)."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 5)
    cx, cy, hw, hh, ang = boxes.T
    local = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])
    c, s = np.cos(ang), np.sin(ang)
    lx = local[None, :, 0] * hw[:, None]
    ly = local[None, :, 1] * hh[:, None]
    x = cx[:, None] + c[:, None] * lx - s[:, None] * ly
    y = cy[:, None] + s[:, None] * lx + c[:, None] * ly
    return np.stack([x, y], axis=-1)


def box_segments(boxes: np.ndarray) -> np.ndarray:
    """The four edges (4K, 4) = (x1, y1, x2, y2) of every box."""
    corners = box_corners(boxes)
    nxt = np.roll(corners, -1, axis=1)
    return np.concatenate([corners, nxt], axis=-1).reshape(-1, 4)


def arena_segments(half_size_m: float) -> np.ndarray:
    """The four walls of the square arena [-h, h]^2 as segments (4, 4)."""
    h = float(half_size_m)
    corners = np.array([[h, h], [-h, h], [-h, -h], [h, -h]])
    return np.concatenate([corners, np.roll(corners, -1, axis=0)], axis=1)


def point_box_distance(px, py, boxes: np.ndarray) -> np.ndarray:
    """Distance (N, K) from points to rotated boxes; 0 inside a box."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 5)
    px = np.asarray(px, dtype=np.float64)[:, None]
    py = np.asarray(py, dtype=np.float64)[:, None]
    cx, cy, hw, hh, ang = (boxes[:, i][None, :] for i in range(5))
    c, s = np.cos(ang), np.sin(ang)
    dx, dy = px - cx, py - cy
    lx = np.abs(c * dx + s * dy) - hw
    ly = np.abs(-s * dx + c * dy) - hh
    return np.hypot(np.maximum(lx, 0.0), np.maximum(ly, 0.0))
