"""The decentralized deployment in network namespaces: router, world, two agent groups."""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = pytest.mark.slow


def test_agents_in_other_namespaces_drive_the_world_over_veth(tmp_path):
    from deploy.security.netns_harness import netns_unavailable

    why = netns_unavailable()
    if why:
        pytest.skip(f"network namespaces unavailable: {why}")
    from deploy.netns_demo import run_demo
    from hnrn_core.policies.registry import make_policy
    from hnrn_core.rollout import run_episode
    from hnrn_core.scenarios import make_scenario
    from hnrn_core.world import World

    res = run_demo("circle-4", groups=2, max_steps=40, policy="target", record=str(tmp_path / "ns.mcap"))
    assert len(set(res["hosts"].values())) == 4 and res["router"].startswith("tcp/10.")
    ep = res["episodes"][0]
    ref = run_episode(World(make_scenario("circle-4", 0)), make_policy("target"), seed=0, max_steps=40)
    assert ep["steps"] == ref.metrics.steps
    assert np.max(np.abs(np.array(ep["final_pose"]) - ref.world.state.pose())) <= 1e-9
    assert (tmp_path / "ns.mcap").stat().st_size > 0
