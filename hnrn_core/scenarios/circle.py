"""circle-N: robots evenly on a 5 m circle, each heading for the opposite point (the paper's 2/4/8/16)."""

from __future__ import annotations

import numpy as np

from hnrn_core.scenarios import register
from hnrn_core.scenarios.base import DEFAULT_RADIUS_M, Scenario

CIRCLE_RADIUS_M = 5.0


def circle_layout(n: int, seed: int, radii: np.ndarray, name: str) -> Scenario:
    # The seed turns the whole circle and jitters headings: the same crossing problem, but
    # seeds differ in how the scans meet the walls, so repeated episodes are not identical.
    rng = np.random.default_rng(seed)
    phase = rng.uniform(0.0, 2 * np.pi)
    ang = phase + 2 * np.pi * np.arange(n) / n
    starts = CIRCLE_RADIUS_M * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    yaws = ang + np.pi + rng.uniform(-0.1, 0.1, n)
    return Scenario(name=name, seed=seed, starts=starts, yaws=yaws, goals=-starts, radii=radii)


@register("circle", "robots on a 5 m circle, targets at the opposite points", paper_sizes=(2, 4, 8, 16))
def build(n: int, seed: int) -> Scenario:
    return circle_layout(n, seed, np.full(n, DEFAULT_RADIUS_M), f"circle-{n}")
