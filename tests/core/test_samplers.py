"""The in-process sampler makes the rows an agent process would: each robot's exploration noise
from its own generator (seeded as the agent seeds it), drawn only when the robot acts, and the
reward and termination of `RewardSpec` on the same values."""

from __future__ import annotations

import numpy as np

from hnrn_core.policies.actor_memory import MEMORY_DIM
from hnrn_core.policies.base import to_cmd_vel
from hnrn_core.policies.hazard import HazardModel
from hnrn_core.policies.hnrn import WEIGHTS_DIR
from hnrn_core.policies.numpy_actor import NumpyActor
from hnrn_core.rollout import observe
from hnrn_core.scenarios import make_scenario
from hnrn_core.training.memory import memory_student
from hnrn_core.training.transitions import PerRobotNoise, RewardSpec, goal_distance, robot_seed
from hnrn_core.world import World
from tests.core.test_one_robot_path import row


def _actor(seed=0) -> NumpyActor:
    rng = np.random.default_rng(seed)
    return NumpyActor({"w0": (0.1 * rng.standard_normal((16, MEMORY_DIM))).astype(np.float32),
                       "b0": np.zeros(16, np.float32),
                       "w1": (0.3 * rng.standard_normal((2, 16))).astype(np.float32), "b1": np.zeros(2, np.float32)})


def test_per_robot_noise_is_each_agents_own():
    hmm = HazardModel.load(WEIGHTS_DIR / "hmm.npz")
    seed = 1_000_123
    world = World(make_scenario("circle-4", seed))
    n = world.n_robots
    batch = memory_student(_actor(), hmm, exploration_noise=0.3, noise_correlation=0.9)
    batch.reset(n, seed)
    noise = PerRobotNoise(n, seed, 0.9)
    noise.install(batch)
    alone = [memory_student(_actor(), hmm, exploration_noise=0.3, noise_correlation=0.9) for _ in range(n)]
    for i, p in enumerate(alone):
        p.reset(1, robot_seed(seed, i))  # as services/agent.py resets its policy at an episode's start
    acted = 0
    for _ in range(60):
        if world.all_done:
            break
        o = observe(world)
        noise.active = o.active
        a = batch.act(o)
        for i, p in enumerate(alone):
            if o.active[i]:  # an agent runs its policy only while its robot is active
                p.act(row(o, i))
                np.testing.assert_allclose(p.last_collision_action[0], batch.last_collision_action[i], atol=1e-9)
                acted += 1
        cmd = to_cmd_vel(a, world.config)
        cmd[~o.active] = 0.0
        world.step(cmd)
    assert acted > 100
    # the noise is really there: the actor alone answers otherwise
    assert not np.allclose(np.clip(batch.actor(batch.last_actor_input), -1, 1), batch.last_collision_action)


def test_reward_spec_variants():
    d_prev, d_now = np.array([2.0, 2.0, 2.0]), np.array([1.9, 2.0, 1.0])
    arrived, hit = np.array([False, False, True]), np.array([False, True, False])
    scans = np.full((3, 360), 3.5)
    r, term = RewardSpec("memory", collision_penalty=-30.0)(d_prev, d_now, arrived, hit, np.zeros(3), scans, 3.5)
    np.testing.assert_allclose(r, [2.5 * 0.1, -30.0, 15.0])
    assert term.tolist() == [False, True, True]
    r, term = RewardSpec("hnrn", collision_penalty=-100.0, collision_terminal=False)(
        d_prev, d_now, arrived, hit, np.zeros(3), scans, 3.5)
    assert r[1] == -100.0 and r[0] == 0.0 and not term.any()
    spec = RewardSpec("memory", -50.0, 1.0, True, 30)
    assert RewardSpec.from_dict(spec.as_dict()) == spec
    np.testing.assert_array_equal(goal_distance([[0.0, 0.0, 1.0]], [[3.0, 4.0]]), [5.0])
