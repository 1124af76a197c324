"""obstacles-N: random-N among static boxes (some rotated) and cylinders (beyond the paper)."""

from __future__ import annotations

import numpy as np

from hnrn_core.scenarios import register
from hnrn_core.scenarios.base import DEFAULT_RADIUS_M, Obstacles
from hnrn_core.scenarios.scatter import scatter_layout

N_CYLINDERS = 4
N_BOXES = 4


def random_obstacles(rng: np.random.Generator) -> Obstacles:
    lim = 4.0
    circles = np.column_stack([rng.uniform(-lim, lim, (N_CYLINDERS, 2)), rng.uniform(0.2, 0.45, N_CYLINDERS)])
    boxes = np.column_stack([
        rng.uniform(-lim, lim, (N_BOXES, 2)),
        rng.uniform(0.2, 0.6, (N_BOXES, 2)),
        rng.uniform(-np.pi, np.pi, N_BOXES),
    ])
    return Obstacles(circles=circles, boxes=boxes)


@register("obstacles", "random-N among 4 cylinders and 4 rotated boxes")
def build(n: int, seed: int):
    rng = np.random.default_rng([seed, 1])
    return scatter_layout(n, seed, np.full(n, DEFAULT_RADIUS_M), random_obstacles(rng), f"obstacles-{n}")
