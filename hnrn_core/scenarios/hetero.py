"""hetero-N: robots of different sizes (radius 0.08-0.3 m) crossing a circle (beyond the paper)."""

from __future__ import annotations

import numpy as np

from hnrn_core.scenarios import register
from hnrn_core.scenarios.circle import circle_layout

RADIUS_RANGE_M = (0.08, 0.3)


@register("hetero", "circle-N with robot radii drawn from 0.08-0.3 m")
def build(n: int, seed: int):
    radii = np.random.default_rng([seed, 2]).uniform(*RADIUS_RANGE_M, n)
    return circle_layout(n, seed, radii, f"hetero-{n}")
