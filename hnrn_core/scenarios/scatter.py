"""random-N: random starts and targets anywhere in the arena (the paper's 20/32)."""

from __future__ import annotations

import numpy as np

from hnrn_core.scenarios import register
from hnrn_core.scenarios.base import ARENA_HALF_M, DEFAULT_RADIUS_M, Obstacles, Scenario
from hnrn_core.scenarios.sampling import sample_points

WALL_MARGIN_M = 0.5
SPACING_M = 0.5
"""Free space between any two robots' discs at the start, and between any two targets."""
MIN_TRAVEL_M = 0.5
"""A target is at least this far from its robot's start."""


def scatter_layout(n: int, seed: int, radii: np.ndarray, obstacles: Obstacles, name: str) -> Scenario:
    rng = np.random.default_rng(seed)
    lim = ARENA_HALF_M - WALL_MARGIN_M
    low, high = np.array([-lim, -lim]), np.array([lim, lim])
    starts = sample_points(rng, radii, low, high, SPACING_M, obstacles)
    goals = sample_points(rng, radii, low, high, SPACING_M, obstacles, avoid=starts, avoid_min_m=MIN_TRAVEL_M)
    yaws = rng.uniform(-np.pi, np.pi, n)
    return Scenario(name=name, seed=seed, starts=starts, yaws=yaws, goals=goals, radii=radii, obstacles=obstacles)


@register("random", "random starts and targets in the arena, 0.5 m apart", paper_sizes=(20, 32))
def build(n: int, seed: int) -> Scenario:
    return scatter_layout(n, seed, np.full(n, DEFAULT_RADIUS_M), Obstacles(), f"random-{n}")
