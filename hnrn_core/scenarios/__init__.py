"""Scenario registry: `make_scenario("circle-8", seed=0)`; names are `<family>-<N>`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from hnrn_core.errors import UserError
from hnrn_core.scenarios.base import ARENA_HALF_M, DEFAULT_RADIUS_M, Obstacles, Scenario


@dataclass(frozen=True)
class Family:
    name: str
    build: Callable[[int, int], Scenario]  # (n_robots, seed) -> Scenario
    description: str
    paper_sizes: tuple[int, ...] = ()


FAMILIES: dict[str, Family] = {}


def register(name: str, description: str, paper_sizes: tuple[int, ...] = ()):
    def wrap(fn):
        FAMILIES[name] = Family(name, fn, description, paper_sizes)
        return fn

    return wrap


class UnknownScenario(UserError, ValueError):
    pass


def parse_name(name: str) -> tuple[str, int]:
    family, sep, count = name.rpartition("-")
    if not sep or family not in FAMILIES or not count.isdigit() or int(count) < 1:
        known = ", ".join(f"{f}-N" for f in FAMILIES)
        raise UnknownScenario(f"unknown scenario {name!r}: use one of {known} with N >= 1 (see `hnrn scenarios`)")
    return family, int(count)


def make_scenario(name: str, seed: int = 0) -> Scenario:
    family, n = parse_name(name)
    return FAMILIES[family].build(n, int(seed))


def list_scenarios() -> list[Family]:
    return list(FAMILIES.values())


# families register themselves on import
from hnrn_core.scenarios import circle, doorway, hetero, obstacles, scatter, training  # noqa: E402,F401

__all__ = ["ARENA_HALF_M", "DEFAULT_RADIUS_M", "FAMILIES", "Obstacles", "Scenario", "UnknownScenario",
           "list_scenarios", "make_scenario", "parse_name"]
