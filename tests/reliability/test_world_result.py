"""A world that fails still writes its result file, with the reason (the soak reads it: a
missing file only said that the world was gone, not why)."""

from __future__ import annotations

import json

import pytest

from tools.faults import Cluster

pytestmark = pytest.mark.slow


def test_failed_world_writes_its_result_with_the_error(tmp_path):
    result = tmp_path / "world.json"
    with Cluster(tmp_path / "logs") as cluster:
        # nobody starts the agents: the world gives up after its startup timeout
        cluster.start("world", "world", ["--scenario", "circle-2", "--startup-timeout", "1", "--result", str(result)])
        assert cluster.wait("world", 60) == 2, cluster.log("world")
    out = json.loads(result.read_text())
    assert out["episodes"] == [] and "participants not live" in out["error"], out
