"""The layouts DDPG trains on: the registry's scenarios plus dense ones made for training
(`ring-N`, `crossing-N`, `dense-N`), so that 30-step episodes are full of encounters (a 5 m
circle needs ~50 steps to first meet); and the checks of the comma-separated names the
training commands take."""

from __future__ import annotations

import numpy as np

from hnrn_core.errors import UserError
from hnrn_core.scenarios import make_scenario
from hnrn_core.scenarios.base import DEFAULT_RADIUS_M, Obstacles, Scenario
from hnrn_core.scenarios.sampling import sample_points


def parse_scenario_mix(text: str) -> tuple[str, ...]:
    """A comma-separated training mix (`random-20,ring-8`), each name checked at once."""
    mix = tuple(s.strip() for s in text.split(",") if s.strip())
    for s in mix:
        try:
            training_scenario(s, 0)
        except (ValueError, UserError) as exc:
            raise UserError(f"bad training scenario {s!r}: {exc}") from None
    return mix


def parse_eval_scenarios(text: str) -> str:
    """The periodic evaluation's comma-separated scenarios (registry names or the training layouts
    of `training_scenario`), each checked now (not at the first evaluation, minutes into a run)."""
    names = [s.strip() for s in text.split(",") if s.strip()]
    if not names:
        raise UserError("--eval-scenarios is empty: name at least one scenario, e.g. random-20")
    for name in names:
        try:
            training_scenario(name, 0)
        except (ValueError, UserError) as exc:
            raise UserError(f"bad evaluation scenario {name!r}: {exc}") from None
    return ",".join(names)


def training_scenario(name: str, seed: int) -> Scenario:
    """A registry scenario, or one of the dense training layouts `ring-N` / `dense-N`."""
    family, _, count = name.rpartition("-")
    n = int(count)
    rng = np.random.default_rng(seed)
    radii = np.full(n, DEFAULT_RADIUS_M)
    if family == "ring":
        r = rng.uniform(max(1.2, 0.6 * n / np.pi), 3.0)
        ang = rng.uniform(0, 2 * np.pi) + 2 * np.pi * np.arange(n) / n
        starts = r * np.stack([np.cos(ang), np.sin(ang)], 1) + rng.uniform(-2, 2, 2)
        yaws = ang + np.pi + rng.uniform(-0.5, 0.5, n)
        return Scenario(name=name, seed=seed, starts=starts, yaws=yaws, goals=2 * starts.mean(0) - starts, radii=radii)
    if family == "crossing":
        # a symmetric crossing at the scale of the arena: N robots on a 2-5 m circle somewhere
        # in it, each heading for the opposite point; all of them meet mid-way at full speed
        r = rng.uniform(max(2.0, 0.6 * n / np.pi), 5.0)
        room = max(0.0, 5.5 - r)
        centre = rng.uniform(-room, room, 2)
        ang = rng.uniform(0, 2 * np.pi) + 2 * np.pi * np.arange(n) / n
        starts = r * np.stack([np.cos(ang), np.sin(ang)], 1) + centre
        yaws = ang + np.pi + rng.uniform(-0.3, 0.3, n)
        return Scenario(name=name, seed=seed, starts=starts, yaws=yaws, goals=2 * centre - starts, radii=radii)
    if family == "dense":
        half = rng.uniform(3.0, 4.0)
        low, high = np.full(2, -half), np.full(2, half)
        starts = sample_points(rng, radii, low, high, 0.5, Obstacles())
        goals = sample_points(rng, radii, low, high, 0.5, Obstacles(), avoid=starts, avoid_min_m=0.5)
        return Scenario(name=name, seed=seed, starts=starts, yaws=rng.uniform(-np.pi, np.pi, n), goals=goals, radii=radii)
    return make_scenario(name, seed)
