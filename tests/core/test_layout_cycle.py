"""Layout cycles (hnrn_core/scenarios/cycle.py): names, sizes, and absent robots that change
nothing for the layout's own robots."""

from __future__ import annotations

import numpy as np
import pytest

from hnrn_core.errors import UserError
from hnrn_core.scenarios import make_scenario
from hnrn_core.scenarios.cycle import cycle_layout, cycle_robots, parse_cycle, with_absent
from hnrn_core.world import World


def test_a_cycle_is_its_names_in_turn_and_as_large_as_its_largest():
    names = parse_cycle(" random-20, ring-4 ,parked-8")
    assert names == ("random-20", "ring-4", "parked-8")
    assert cycle_robots(names) == 20
    assert [cycle_layout(names, e) for e in range(5)] == ["random-20", "ring-4", "parked-8", "random-20", "ring-4"]
    assert parse_cycle("circle-4") == ("circle-4",)


@pytest.mark.parametrize("text", ["", " , ", "ring-4,nowhere-3", "ring-x"])
def test_a_bad_cycle_is_refused_with_a_user_error(text):
    with pytest.raises(UserError):
        parse_cycle(text)


@pytest.mark.parametrize("name,seed", [("ring-4", 0), ("random-20", 3), ("obstacles-8", 1)])
def test_absent_robots_are_out_of_every_scan_and_never_move(name, seed):
    sc = make_scenario(name, seed)
    n = sc.n_robots
    alone, padded = World(sc), World(with_absent(sc, n + 7))
    for i in range(n, n + 7):
        padded.mark_lost(i)
    rng = np.random.default_rng(seed)
    for _ in range(20):
        cmd = np.column_stack([rng.uniform(0, 1, n), rng.uniform(-1, 1, n)])
        np.testing.assert_array_equal(padded.scans()[:n], alone.scans())
        a, b = alone.step(cmd), padded.step(np.vstack([cmd, np.ones((7, 2))]))
        np.testing.assert_array_equal(a.arrived, b.arrived)
        np.testing.assert_array_equal(a.collided, b.collided)
        np.testing.assert_array_equal(padded.state.pose()[:n], alone.state.pose())
    parked = with_absent(sc, n + 7).starts[n:]
    np.testing.assert_array_equal(padded.state.pose()[n:, :2], parked)
    # parked apart from each other and far beyond the arena and any laser's reach of it
    assert np.min(np.abs(parked)) > sc.arena_half_m + 3.5 + 1.0
    assert np.min(np.diff(parked[:, 0])) > 1.0


def test_a_layout_larger_than_the_world_is_refused():
    with pytest.raises(ValueError):
        with_absent(make_scenario("ring-8", 0), 4)
    sc = make_scenario("ring-8", 0)
    assert with_absent(sc, 8) is sc
