"""The PettingZoo parallel environment over World."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test

from hnrn_core.env import env as aec_env
from hnrn_core.env import parallel_env, robot_frame_goal
from hnrn_core.policies.target import TargetPolicy
from hnrn_core.rollout import observe, run_episode
from hnrn_core.scenarios import make_scenario
from hnrn_core.world import World


def test_pettingzoo_parallel_api_test_passes():
    parallel_api_test(parallel_env(scenario="circle-8", seed=0), num_cycles=200)


def test_pettingzoo_parallel_api_test_passes_with_flat_observations():
    parallel_api_test(parallel_env(scenario="obstacles-4", seed=1, flat_obs=True), num_cycles=100)


def test_pettingzoo_aec_api_test_passes_through_the_conversion():
    api_test(aec_env("circle-4", seed=0, flat_obs=True), num_cycles=30)


def test_pettingzoo_seed_test_passes():
    parallel_seed_test(lambda: parallel_env("obstacles-4", seed=0), num_cycles=50)


def test_spaces_and_observations():
    env = parallel_env("circle-4", seed=0)
    obs, infos = env.reset(seed=0)
    assert env.possible_agents == [f"robot_{i}" for i in range(4)] and env.agents == env.possible_agents
    space = env.observation_space("robot_0")
    assert set(space.spaces) == {"scan", "goal", "velocity"} and space["scan"].shape == (360,)
    assert env.action_space("robot_3").shape == (2,)
    assert env.action_space("robot_3").low.min() == -1.0 and env.action_space("robot_3").high.max() == 1.0
    for a in env.agents:
        assert space.contains(obs[a])
        assert not infos[a]["arrived"] and not infos[a]["collided"]
    np.testing.assert_allclose(obs["robot_1"]["scan"], env.world.scans()[1].astype(np.float32))
    flat = parallel_env("circle-4", seed=0, flat_obs=True)
    fobs, _ = flat.reset(seed=0)
    assert flat.observation_space("robot_0").shape == (364,) and flat.observation_space("robot_0").contains(fobs["robot_0"])


def test_goal_in_robot_frame():
    pose = np.array([[1.0, 2.0, math.pi / 2], [0.0, 0.0, 0.0]])
    goal = np.array([[1.0, 5.0], [-2.0, 1.0]])
    np.testing.assert_allclose(robot_frame_goal(pose, goal), [[3.0, 0.0], [-2.0, 1.0]], atol=1e-12)


def test_reset_is_seeded_and_advances_without_a_seed():
    env = parallel_env("random-6", seed=5)
    a, _ = env.reset(seed=5)
    b, _ = env.reset(seed=5)
    np.testing.assert_array_equal(a["robot_2"]["scan"], b["robot_2"]["scan"])
    env.reset()
    assert env.episode_seed == 6
    np.testing.assert_array_equal(env.world.scenario.starts, make_scenario("random-6", 6).starts)


def test_env_steps_the_same_world_as_the_roll_out():
    """Target-controller actions through the env give exactly the in-process roll-out's poses."""
    env = parallel_env("circle-4", seed=3)
    env.reset(seed=3)
    policy = TargetPolicy()
    env_poses = []
    while env.agents:
        action = policy.act(observe(env.world))
        env.step({a: action[int(a.split("_")[1])] for a in env.agents})
        env_poses.append(env.world.state.pose())
    res = run_episode(World(make_scenario("circle-4", 3)), TargetPolicy(), seed=3, record=True)
    ref = np.array(res.trajectory.poses[1:])
    np.testing.assert_array_equal(np.array(env_poses), ref)


def test_rewards_terminations_and_removal():
    env = parallel_env("circle-2", seed=0)
    env.reset(seed=0)
    d0 = env._dist.copy()
    obs, rew, term, trunc, info = env.step({"robot_0": np.array([1.0, 0.0]), "robot_1": np.array([0.0, 0.0])})
    gained = d0[0] - env._dist[0]
    assert gained > 0.09 and rew["robot_0"] == pytest.approx(2.5 * gained)
    assert rew["robot_1"] == 0.0 and not any(term.values()) and not any(trunc.values())
    # the target controller drives both along the diameter, into each other
    policy = TargetPolicy()
    while env.agents == ["robot_0", "robot_1"]:
        prev = env._dist.copy()
        action = policy.act(observe(env.world))
        obs, rew, term, trunc, info = env.step({"robot_0": action[0], "robot_1": action[1]})
    assert term["robot_0"] and term["robot_1"] and info["robot_0"]["collided"]
    assert rew["robot_0"] == pytest.approx(-15.0 + 2.5 * (prev[0] - env._dist[0]))
    assert env.agents == []
    assert env.world.state.collided.all()


def test_arrival_reward():
    env = parallel_env("random-1", seed=2)
    env.reset(seed=2)
    policy = TargetPolicy()
    while env.agents:
        _, rew, term, _, info = env.step({"robot_0": policy.act(observe(env.world))[0]})
    assert term["robot_0"] and info["robot_0"]["arrived"] and rew["robot_0"] == 15.0


def test_truncation_after_max_cycles():
    env = parallel_env("random-3", seed=0, max_cycles=3)
    env.reset(seed=0)
    for k in range(3):
        _, _, term, trunc, _ = env.step({a: np.zeros(2) for a in env.agents})
    assert all(trunc.values()) and not any(term.values()) and env.agents == []


def test_bad_actions_fail_loudly():
    env = parallel_env("circle-2", seed=0)
    env.reset(seed=0)
    with pytest.raises(KeyError, match="unknown agent"):
        env.step({"robot_0": np.zeros(2), "robot_1": np.zeros(2), "robot_9": np.zeros(2)})
    with pytest.raises(KeyError, match="no action"):
        env.step({"robot_0": np.zeros(2)})
    with pytest.raises(ValueError, match="NaN"):
        env.step({"robot_0": np.array([np.nan, 0.0]), "robot_1": np.zeros(2)})


def test_state_is_global():
    env = parallel_env("circle-4", seed=0)
    env.reset(seed=0)
    assert env.state().shape == (4, 5)
