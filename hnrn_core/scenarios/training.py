"""Training layouts: dense encounters the evaluation scenarios hold only now and then.

- `ring-N`: N robots on a small circle somewhere in the arena, each heading for the opposite
  point (a tight, fast head-on meeting).
- `crossing-N`: the same at the scale of the arena (a 2-5 m circle).
- `dense-N`: random starts and targets packed into a 6-8 m square.
- `parked-N`: N robots whose targets lie among N robots' worth of standing discs. In random-N
  the last robots to arrive find their targets among robots that arrived before them and
  stand still; a policy that never had to pass close by standing robots to reach a target
  stalls there. Here every robot has to.

They are registered scenarios, so a world service builds them as it builds the evaluation ones.
"""

from __future__ import annotations

import numpy as np

from hnrn_core.scenarios import register
from hnrn_core.scenarios.base import ARENA_HALF_M, DEFAULT_RADIUS_M, Obstacles, Scenario
from hnrn_core.scenarios.sampling import sample_points
from hnrn_core.scenarios.scatter import WALL_MARGIN_M


@register("ring", "training layout: N robots on a small circle, each heading for the opposite point")
def ring(n: int, seed: int) -> Scenario:
    rng = np.random.default_rng(seed)
    r = rng.uniform(max(1.2, 0.6 * n / np.pi), 3.0)
    ang = rng.uniform(0, 2 * np.pi) + 2 * np.pi * np.arange(n) / n
    starts = r * np.stack([np.cos(ang), np.sin(ang)], 1) + rng.uniform(-2, 2, 2)
    yaws = ang + np.pi + rng.uniform(-0.5, 0.5, n)
    return Scenario(name=f"ring-{n}", seed=seed, starts=starts, yaws=yaws, goals=2 * starts.mean(0) - starts,
                    radii=np.full(n, DEFAULT_RADIUS_M))


@register("crossing", "training layout: a symmetric crossing on a 2-5 m circle somewhere in the arena")
def crossing(n: int, seed: int) -> Scenario:
    # all of them meet mid-way at full speed
    rng = np.random.default_rng(seed)
    r = rng.uniform(max(2.0, 0.6 * n / np.pi), 5.0)
    room = max(0.0, 5.5 - r)
    centre = rng.uniform(-room, room, 2)
    ang = rng.uniform(0, 2 * np.pi) + 2 * np.pi * np.arange(n) / n
    starts = r * np.stack([np.cos(ang), np.sin(ang)], 1) + centre
    yaws = ang + np.pi + rng.uniform(-0.3, 0.3, n)
    return Scenario(name=f"crossing-{n}", seed=seed, starts=starts, yaws=yaws, goals=2 * centre - starts,
                    radii=np.full(n, DEFAULT_RADIUS_M))


@register("dense", "training layout: random starts and targets packed into a 6-8 m square")
def dense(n: int, seed: int) -> Scenario:
    rng = np.random.default_rng(seed)
    radii = np.full(n, DEFAULT_RADIUS_M)
    half = rng.uniform(3.0, 4.0)
    low, high = np.full(2, -half), np.full(2, half)
    starts = sample_points(rng, radii, low, high, 0.5, Obstacles())
    goals = sample_points(rng, radii, low, high, 0.5, Obstacles(), avoid=starts, avoid_min_m=0.5)
    return Scenario(name=f"dense-{n}", seed=seed, starts=starts, yaws=rng.uniform(-np.pi, np.pi, n), goals=goals,
                    radii=radii)


PARKED_SPACING_M = 0.5
"""Free space between standing discs, targets and starts: random-N's spacing, so the gaps a
robot has to take to its target are as narrow as those between robots that arrived there."""


@register("parked", "training layout: targets among standing robot-sized discs (robots that arrived)")
def parked(n: int, seed: int) -> Scenario:
    rng = np.random.default_rng([seed, 7])
    radii = np.full(n, DEFAULT_RADIUS_M)
    # a square of about 3.6 m^2 per disc and target (random sequential placement fills about
    # half of the plane at this spacing), within the arena
    half = min(5.5, rng.uniform(1.0, 1.3) * max(2.5, 0.95 * np.sqrt(n)))
    low, high = np.full(2, -half), np.full(2, half)
    standing = sample_points(rng, radii, low, high, PARKED_SPACING_M, Obstacles())
    discs = Obstacles(circles=np.column_stack([standing, radii]))
    goals = sample_points(rng, radii, low, high, PARKED_SPACING_M, discs)
    lim = ARENA_HALF_M - WALL_MARGIN_M
    # starts anywhere, clear of the discs, at least 1.5 m from the robot's own target (a target
    # may lie where another robot starts: that robot is gone before anyone arrives there)
    starts = sample_points(rng, radii, np.full(2, -lim), np.full(2, lim), PARKED_SPACING_M, discs,
                           avoid=goals, avoid_min_m=1.5)
    return Scenario(name=f"parked-{n}", seed=seed, starts=starts, yaws=rng.uniform(-np.pi, np.pi, n), goals=goals,
                    radii=radii, obstacles=discs)

