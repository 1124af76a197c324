"""What a scenario is: start poses, targets, robot radii and static obstacles, all arrays."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

ARENA_HALF_M = 6.0
"""The arena is the square [-6, 6] m x [-6, 6] m (12 m x 12 m), walls on its border."""

DEFAULT_RADIUS_M = 0.225
"""TurtleBot3-Burger-like robot: two robots touch at 0.45 m between centres."""


def _empty(cols: int) -> np.ndarray:
    return np.zeros((0, cols), dtype=np.float64)


@dataclass(frozen=True)
class Obstacles:
    """Static obstacles: circles (M, 3) = (x, y, r) and boxes (K, 5) = (cx, cy, half_w, half_h, angle)."""

    circles: np.ndarray = field(default_factory=lambda: _empty(3))
    boxes: np.ndarray = field(default_factory=lambda: _empty(5))

    def __post_init__(self):
        object.__setattr__(self, "circles", np.asarray(self.circles, dtype=np.float64).reshape(-1, 3))
        object.__setattr__(self, "boxes", np.asarray(self.boxes, dtype=np.float64).reshape(-1, 5))

    def to_dict(self) -> dict:
        return {"circles": self.circles.tolist(), "boxes": self.boxes.tolist()}


@dataclass(frozen=True)
class Scenario:
    """One seeded episode layout. Arrays are float64, one row per robot."""

    name: str
    seed: int
    starts: np.ndarray  # (N, 2) metres
    yaws: np.ndarray  # (N,) radians
    goals: np.ndarray  # (N, 2) metres
    radii: np.ndarray  # (N,) metres
    obstacles: Obstacles = field(default_factory=Obstacles)
    arena_half_m: float = ARENA_HALF_M

    def __post_init__(self):
        for attr, shape in (("starts", (-1, 2)), ("goals", (-1, 2)), ("yaws", (-1,)), ("radii", (-1,))):
            object.__setattr__(self, attr, np.asarray(getattr(self, attr), dtype=np.float64).reshape(shape))
        n = self.starts.shape[0]
        for attr in ("yaws", "goals", "radii"):
            if getattr(self, attr).shape[0] != n:
                raise ValueError(f"scenario {self.name}: {attr} has {getattr(self, attr).shape[0]} rows, starts has {n}")

    @property
    def n_robots(self) -> int:
        return int(self.starts.shape[0])
