"""A short `hnrn bench soak`: faults every few seconds, all survived, nothing lost on the way."""

from __future__ import annotations

import pytest

from tools.bench_soak import soak

pytestmark = pytest.mark.slow


def test_short_soak_survives_every_fault_and_loses_no_message(tmp_path):
    res = soak(agents=4, minutes=0.4, fault_every_s=3.0, recorder_every=3, policy="target", out_dir=str(tmp_path),
               rss_every_s=4.0, progress=False)
    assert res["faults_injected"] >= 5
    assert res["faults"]["agent_kill"]["injected"] >= 3 and res["faults"]["recorder_drop"]["injected"] >= 1
    assert res["faults_survived"] == res["faults_injected"], res["faults"]
    assert res["messages_published"] > 3000
    assert res["world_result_written"] and res["world_error"] is None and res["steps"] > 100, \
        (res["world_exit"], res["world_error"])
    assert set(res["max_rss_mb"]) >= {"router", "world", "agent", "recorder"}
    # every kind of recorded message was accounted for, and the split adds up
    assert set(res["messages_by_topic"]) >= {"state", "scan", "pose", "goal", "clock", "scene", "cmd_vel", "events"}
    assert res["messages_lost"] == res["messages_lost_graceful"] + res["messages_lost_during_faults"]
    # nothing published while a recorder was up is missing from the recordings ...
    assert res["messages_lost_graceful"] == 0, (res["lost_graceful_at_s"], res["messages_by_topic"])
    # ... nor what was published while one was dead or starting: a restarted recorder fetches it
    # from the publishers' caches, back to its predecessor's death
    assert res["messages_lost_during_faults"] == 0, (res["lost_during_faults_at_s"], res["fault_windows_s"])
    assert len(res["recordings"]) == res["faults"]["recorder_drop"]["injected"] + 1
    # the faults went through the launcher's supervisor: one restart per kill
    assert [d["action"] for d in res["restarts"]] == ["restart"] * res["faults_injected"], res["restarts"]
