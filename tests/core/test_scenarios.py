"""Every scenario family: seeded, reproducible, and a valid start (no overlaps, reachable targets)."""

from __future__ import annotations

import numpy as np
import pytest

from hnrn_core import geometry
from hnrn_core.errors import UserError
from hnrn_core.scenarios import FAMILIES, list_scenarios, make_scenario, parse_name
from hnrn_core.scenarios.base import ARENA_HALF_M
from hnrn_core.world import World

NAMES = ["circle-2", "circle-4", "circle-8", "circle-16", "random-20", "random-32", "obstacles-8", "obstacles-16",
         "hetero-8", "hetero-16", "doorway-6", "doorway-12", "ring-2", "ring-12", "crossing-16", "dense-16",
         "parked-8", "parked-20"]
SEEDS = [0, 1, 7]


def test_every_family_is_covered():
    assert {parse_name(n)[0] for n in NAMES} == set(FAMILIES)
    assert [f.name for f in list_scenarios()] == list(FAMILIES)


@pytest.mark.parametrize("name", NAMES)
def test_seeded_reproducibility(name):
    a, b, c = make_scenario(name, 3), make_scenario(name, 3), make_scenario(name, 4)
    for attr in ("starts", "yaws", "goals", "radii"):
        np.testing.assert_array_equal(getattr(a, attr), getattr(b, attr))
    np.testing.assert_array_equal(a.obstacles.circles, b.obstacles.circles)
    np.testing.assert_array_equal(a.obstacles.boxes, b.obstacles.boxes)
    assert not np.array_equal(a.starts, c.starts) or not np.array_equal(a.yaws, c.yaws)
    assert a.n_robots == parse_name(name)[1] and a.name == name and a.seed == 3


def _clearance(points, radii, obstacles):
    """Smallest free distance from each robot disc to any obstacle (inf without obstacles)."""
    out = np.full(points.shape[0], np.inf)
    c = obstacles.circles
    if c.shape[0]:
        d = np.hypot(points[:, None, 0] - c[None, :, 0], points[:, None, 1] - c[None, :, 1]) - c[None, :, 2]
        out = np.minimum(out, d.min(axis=1) - radii)
    if obstacles.boxes.shape[0]:
        d = geometry.point_box_distance(points[:, 0], points[:, 1], obstacles.boxes)
        out = np.minimum(out, d.min(axis=1) - radii)
    return out


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("name", NAMES)
def test_valid_start(name, seed):
    sc = make_scenario(name, seed)
    r = sc.radii
    for pts in (sc.starts, sc.goals):
        # inside the arena with the whole disc
        assert np.all(np.abs(pts) + r[:, None] < sc.arena_half_m)
        # clear of obstacles
        assert np.all(_clearance(pts, r, sc.obstacles) > 0.0)
    # no two robots overlap at the start
    d = np.hypot(*(sc.starts[:, None, :] - sc.starts[None, :, :]).transpose(2, 0, 1))
    np.fill_diagonal(d, np.inf)
    assert np.all(d > r[:, None] + r[None, :])
    # targets at least 0.5 m from their starts
    assert np.all(np.hypot(*(sc.goals - sc.starts).T) >= 0.5)
    # and the world agrees nobody touches anything
    assert not World(sc).collisions().any()
    assert sc.arena_half_m == ARENA_HALF_M


@pytest.mark.parametrize("name", ["random-20", "random-32", "obstacles-16", "doorway-12", "parked-16"])
def test_scattered_layouts_keep_0_5_m_between_robots_and_between_targets(name):
    sc = make_scenario(name, 0)
    r = sc.radii
    for pts in (sc.starts, sc.goals):
        d = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1))
        np.fill_diagonal(d, np.inf)
        assert np.all(d - r[:, None] - r[None, :] >= 0.5)


def test_circle_targets_are_the_opposite_points():
    sc = make_scenario("circle-8", 5)
    np.testing.assert_allclose(sc.goals, -sc.starts)
    np.testing.assert_allclose(np.hypot(*sc.starts.T), 5.0)


def test_hetero_radii_range():
    r = make_scenario("hetero-16", 2).radii
    assert r.min() >= 0.08 and r.max() <= 0.3 and np.ptp(r) > 0.05


def test_doorway_robots_cross_the_wall():
    sc = make_scenario("doorway-10", 1)
    assert np.all(np.sign(sc.starts[:, 0]) == -np.sign(sc.goals[:, 0]))
    assert sc.obstacles.boxes.shape[0] == 2


def test_obstacles_family_has_rotated_boxes_and_cylinders():
    ob = make_scenario("obstacles-8", 0).obstacles
    assert ob.circles.shape == (4, 3) and ob.boxes.shape == (4, 5) and np.any(np.abs(ob.boxes[:, 4]) > 0.1)


@pytest.mark.parametrize("bad", ["circle", "circle-0", "circle-x", "nowhere-4", "", "-4"])
def test_unknown_names_are_user_errors(bad):
    with pytest.raises(UserError, match="unknown scenario"):
        make_scenario(bad, 0)


def test_overcrowded_scenario_is_a_user_error():
    with pytest.raises(UserError, match="too crowded"):
        make_scenario("random-400", 0)


@pytest.mark.parametrize("seed", range(10))
def test_parked_targets_lie_among_standing_discs_as_close_as_random_n_packs_robots(seed):
    sc = make_scenario("parked-16", seed)
    discs = sc.obstacles.circles
    assert discs.shape == (16, 3) and np.all(discs[:, 2] == sc.radii[0])
    # the discs keep the spacing robots keep in random-N, and so do the targets from the discs
    gap = np.hypot(*(discs[:, None, :2] - discs[None, :, :2]).transpose(2, 0, 1)) - 2 * discs[0, 2]
    np.fill_diagonal(gap, np.inf)
    assert gap.min() >= 0.5
    to_disc = np.hypot(*(sc.goals[:, None, :] - discs[None, :, :2]).transpose(2, 0, 1)) - discs[0, 2] - sc.radii[0]
    assert to_disc.min() >= 0.5
    # "among": the median target has a disc within 1.2 m of free space, every one within 3 m
    nearest = to_disc.min(axis=1)
    assert np.median(nearest) < 1.2 and nearest.max() < 3.0
    assert np.all(np.hypot(*(sc.goals - sc.starts).T) >= 1.5)


def test_training_layouts_are_the_registry_scenarios():
    from hnrn_core.training.training_scenarios import training_scenario

    for name in ("ring-4", "crossing-8", "dense-16", "parked-8", "random-20"):
        a, b = training_scenario(name, 3), make_scenario(name, 3)
        np.testing.assert_array_equal(a.starts, b.starts)
        np.testing.assert_array_equal(a.goals, b.goals)
