"""Speed guard: exact limits on the backward and forward speed, and the reversing collision it prevents."""

import numpy as np
import pytest

from hnrn_core.policies.registry import make_policy
from hnrn_core.policies.safety import SpeedGuard
from hnrn_core.rollout import run_episode
from hnrn_core.scenarios.base import Obstacles, Scenario
from hnrn_core.world import World, WorldConfig

OPEN = 3.5


def test_backward_speed_is_limited_by_the_free_space_behind():
    g = SpeedGuard()  # rear: +-60 degrees, margin 0.1 m, full reverse from 0.3 m of free space
    scan = np.full((4, 360), OPEN)
    scan[1, 180] = 0.225 + 0.1 + 0.15  # half the ramp free straight behind
    scan[2, 180 + 60] = 0.3  # at the sector's edge (60 degrees off straight back): counts
    scan[3, 180 + 61] = 0.3  # just outside it: does not
    radius = np.full(4, 0.225)
    act = np.array([[-1.0, 0.7], [-1.0, -0.2], [-0.4, 0.0], [-0.4, 0.1]])
    out = g(act, scan, radius)
    np.testing.assert_allclose(out, [[-1.0, 0.7], [-0.5, -0.2], [0.0, 0.0], [-0.4, 0.1]])
    np.testing.assert_array_equal(act[:, 0], [-1.0, -1.0, -0.4, -0.4])  # the input is not modified


def test_forward_speed_is_limited_by_the_free_space_beside():
    g = SpeedGuard()  # side: 45-135 degrees either side, no margin, full speed from 0.2 m free
    scan = np.full((5, 360), OPEN)
    scan[0, 90] = 0.225 + 0.05  # a quarter of the ramp free on the left
    scan[1, 270] = 0.225 + 0.1  # half of it on the right
    scan[2, 44] = 0.25  # ahead of the side sector: not the side guard's business
    scan[3, 136] = 0.25  # behind it, but within the rear sector: limits reversing only
    act = np.array([[1.0, 0.3], [0.8, -1.0], [1.0, 0.0], [1.0, 0.0], [0.1, 0.0]])
    np.testing.assert_allclose(g(act, scan, np.full(5, 0.225)), [[0.25, 0.3], [0.5, -1.0], [1.0, 0.0], [1.0, 0.0], [0.1, 0.0]])


def test_the_side_limit_can_be_switched_off_and_turns_always_pass():
    scan = np.full((3, 360), 0.2)  # boxed in on every side
    act = np.array([[0.8, -1.0], [0.0, 1.0], [-1.0, 0.5]])
    r = np.full(3, 0.225)
    np.testing.assert_array_equal(SpeedGuard(side=False)(act, scan, r), [[0.8, -1.0], [0.0, 1.0], [0.0, 0.5]])
    np.testing.assert_array_equal(SpeedGuard()(act, scan, r), [[0.0, -1.0], [0.0, 1.0], [0.0, 0.5]])


@pytest.mark.parametrize("method, collides", [("hnrn-paper", True), ("hnrn", False)])
def test_a_robot_with_its_target_behind_does_not_back_into_an_obstacle(method, collides):
    """Shipped weights. The target is 3 m straight behind with a post in between: eqs 6-8 say
    full reverse, and the paper's hierarchy backs into the post within 1.5 s."""
    sc = Scenario(name="post-behind", seed=0, starts=np.array([[0.0, 0.0]]), yaws=np.array([0.0]),
                  goals=np.array([[-3.0, 0.0]]), radii=np.array([0.225]),
                  obstacles=Obstacles(circles=np.array([[-1.0, 0.0, 0.3]]), boxes=np.zeros((0, 5))))
    res = run_episode(World(sc, WorldConfig()), make_policy(method), seed=0)
    assert bool(res.world.state.collided[0]) is collides
    assert bool(res.world.state.arrived[0]) is not collides
