"""doorway-N: a wall splits the arena with one 1.2 m door; robots swap sides (beyond the paper)."""

from __future__ import annotations

import numpy as np

from hnrn_core.scenarios import register
from hnrn_core.scenarios.base import ARENA_HALF_M, DEFAULT_RADIUS_M, Obstacles, Scenario
from hnrn_core.scenarios.sampling import sample_points

DOOR_WIDTH_M = 1.2
WALL_HALF_THICKNESS_M = 0.1


def doorway_obstacles() -> Obstacles:
    h = ARENA_HALF_M
    seg = (h - DOOR_WIDTH_M / 2) / 2  # half length of each wall piece
    centre = DOOR_WIDTH_M / 2 + seg
    boxes = [[0.0, centre, WALL_HALF_THICKNESS_M, seg, 0.0], [0.0, -centre, WALL_HALF_THICKNESS_M, seg, 0.0]]
    return Obstacles(boxes=np.array(boxes))


@register("doorway", "a wall with a 1.2 m door across the arena; half the robots cross each way")
def build(n: int, seed: int) -> Scenario:
    rng = np.random.default_rng(seed)
    obstacles = doorway_obstacles()
    radii = np.full(n, DEFAULT_RADIUS_M)
    left = np.arange(n) % 2 == 0
    lo_l, hi_l = np.array([-5.5, -5.5]), np.array([-0.8, 5.5])
    lo_r, hi_r = np.array([0.8, -5.5]), np.array([5.5, 5.5])
    low_s = np.where(left[:, None], lo_l, lo_r)
    high_s = np.where(left[:, None], hi_l, hi_r)
    low_g = np.where(left[:, None], lo_r, lo_l)
    high_g = np.where(left[:, None], hi_r, hi_l)
    starts = sample_points(rng, radii, low_s, high_s, 0.5, obstacles)
    goals = sample_points(rng, radii, low_g, high_g, 0.5, obstacles)
    yaws = np.where(left, 0.0, np.pi) + rng.uniform(-0.5, 0.5, n)
    return Scenario(name=f"doorway-{n}", seed=seed, starts=starts, yaws=yaws, goals=goals, radii=radii, obstacles=obstacles)
