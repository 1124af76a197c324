"""A world cycling through layouts of different sizes (hnrn_core/scenarios/cycle.py), with real
agent processes over Zenoh: each episode equals the in-process episode of its own layout, so the
spare robots of a smaller layout are neither seen, nor moved, nor counted."""

from __future__ import annotations

import numpy as np
import pytest

from deploy.launch import LaunchConfig, launch

pytestmark = pytest.mark.slow

CYCLE, SEED, STEPS = "ring-2,ring-4", 7, 120


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("cycle")
    cfg = LaunchConfig(scenario=CYCLE, seed=SEED, episodes=3, max_steps=STEPS, progress=False, policy="hnrn",
                       log_dir=str(tmp / "logs"), startup_timeout_s=60, extra_world_args=["--lockstep-timeout", "20"])
    res = launch(cfg)
    assert res.returncode == 0, res.log_dir
    return res


def test_a_cycle_runs_its_layouts_in_turn_in_a_world_of_its_largest(run):
    world = run.worlds[0]
    assert [e["scenario"] for e in world["episodes"]] == ["ring-2", "ring-4", "ring-2"]
    assert [e["metrics"]["n_robots"] for e in world["episodes"]] == [2, 4, 2]
    assert len(run.pids) == 1 + 1 + 4  # router, world, one agent per robot of the largest layout


def test_each_episode_of_a_cycle_equals_its_layout_alone_in_process(run):
    from hnrn_core.policies.registry import make_policy
    from hnrn_core.rollout import run_episode
    from hnrn_core.scenarios import make_scenario
    from hnrn_core.world import World

    for e, ep in enumerate(run.worlds[0]["episodes"]):
        policy = make_policy("hnrn")
        ref = run_episode(World(make_scenario(ep["scenario"], SEED + e)), policy, seed=SEED + e, max_steps=STEPS)
        assert ep["seed"] == SEED + e
        assert ep["steps"] == ref.metrics.steps
        assert np.max(np.abs(np.array(ep["final_pose"]) - ref.world.state.pose())) <= 1e-9, e
        assert ep["metrics"]["robot_success_rate"] == ref.metrics.robot_success_rate
        assert ep["lost"] == 0  # the absent robots are not the layout's lost ones
