"""A layout cycle: one world of N robots that runs several layouts in turn, episode e the
(e mod len)-th, e.g. `random-32,random-24,random-20`.

Why: a distributed world's robots are agent processes, one per robot, started once, so a
world cannot change its robot count between episodes. A cycle lets one fleet train on a mix of
layouts as the in-process trainer does: the world has as many robots as the cycle's largest
layout, and a smaller layout's spare robots are absent (`with_absent`): parked far outside the
arena, out of every laser's range, and marked lost before step 0, so they never move, are never
seen, send no experience and count in no metric.
"""

from __future__ import annotations

import numpy as np

from hnrn_core.errors import UserError
from hnrn_core.scenarios.base import DEFAULT_RADIUS_M, Scenario

ABSENT_AT_M = 1000.0
"""Where absent robots park: (ABSENT_AT_M + ABSENT_SPACING_M * k, ABSENT_AT_M), far beyond the
arena (6 m) and the laser's range (3.5 m), each clear of the next."""
ABSENT_SPACING_M = 10.0


def parse_cycle(text: str) -> tuple[str, ...]:
    """The layout names of a cycle (`random-20` alone is a cycle of one), each checked."""
    from hnrn_core.scenarios import parse_name

    names = tuple(s.strip() for s in str(text).split(",") if s.strip())
    if not names:
        raise UserError(f"scenario {text!r} names no layout: pass e.g. circle-4, or random-32,ring-12 for a cycle")
    for name in names:
        parse_name(name)
    return names


def cycle_robots(names: tuple[str, ...]) -> int:
    """The robots of a world running the cycle: its largest layout's."""
    from hnrn_core.scenarios import parse_name

    return max(parse_name(n)[1] for n in names)


def cycle_layout(names: tuple[str, ...], episode: int) -> str:
    """The layout of episode `episode`."""
    return names[int(episode) % len(names)]


def with_absent(scenario: Scenario, n_robots: int) -> Scenario:
    """`scenario` with robots appended up to `n_robots`, parked far outside the arena on their
    own goals (the world marks them lost: see the module doc)."""
    extra = int(n_robots) - scenario.n_robots
    if extra < 0:
        raise ValueError(f"scenario {scenario.name} has {scenario.n_robots} robots, more than {n_robots}")
    if extra == 0:
        return scenario
    parked = np.stack([ABSENT_AT_M + ABSENT_SPACING_M * np.arange(extra), np.full(extra, ABSENT_AT_M)], axis=1)
    return Scenario(scenario.name, scenario.seed, np.vstack([scenario.starts, parked]),
                    np.concatenate([scenario.yaws, np.zeros(extra)]), np.vstack([scenario.goals, parked]),
                    np.concatenate([scenario.radii, np.full(extra, DEFAULT_RADIUS_M)]), scenario.obstacles,
                    scenario.arena_half_m)
