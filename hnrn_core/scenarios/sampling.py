"""Seeded placement helpers shared by the scenario families."""

from __future__ import annotations

import numpy as np

from hnrn_core import geometry
from hnrn_core.errors import UserError
from hnrn_core.scenarios.base import Obstacles


class PlacementError(UserError, RuntimeError):
    pass


def clear_of_obstacles(p: np.ndarray, r: float, obstacles: Obstacles, margin: float) -> bool:
    c = obstacles.circles
    if c.shape[0] and np.any(np.hypot(c[:, 0] - p[0], c[:, 1] - p[1]) < c[:, 2] + r + margin):
        return False
    b = obstacles.boxes
    if b.shape[0] and np.any(geometry.point_box_distance(p[None, 0], p[None, 1], b)[0] < r + margin):
        return False
    return True


def sample_points(rng: np.random.Generator, radii: np.ndarray, low: np.ndarray, high: np.ndarray,
                  spacing_m: float, obstacles: Obstacles, avoid: np.ndarray | None = None,
                  avoid_min_m: float = 0.0, tries: int = 20000) -> np.ndarray:
    """Rejection-sample one point per robot in the box [low, high] (per robot rows or shared).

    Points keep `spacing_m` of free space between robot discs, clear of obstacles, and at least
    `avoid_min_m` from the matching row of `avoid` (e.g. a robot's own start).
    """
    n = radii.shape[0]
    low = np.broadcast_to(np.asarray(low, float), (n, 2))
    high = np.broadcast_to(np.asarray(high, float), (n, 2))
    pts = np.zeros((n, 2))
    for i in range(n):
        for _ in range(tries):
            p = rng.uniform(low[i], high[i])
            if i and np.any(np.hypot(*(pts[:i] - p).T) < radii[:i] + radii[i] + spacing_m):
                continue
            if avoid is not None and np.hypot(*(avoid[i] - p)) < avoid_min_m:
                continue
            if not clear_of_obstacles(p, radii[i], obstacles, spacing_m):
                continue
            pts[i] = p
            break
        else:
            raise PlacementError(f"could not place robot {i} of {n}: the arena is too crowded for this scenario")
    return pts
