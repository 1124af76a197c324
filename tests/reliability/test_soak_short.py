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
    assert res["messages_published"] > 500
    assert res["messages_lost"] == 0
    assert res["steps"] > 100
    assert set(res["max_rss_mb"]) >= {"router", "world", "agent", "recorder"}
