"""Realtime mode: an agent that stops answering (frozen with SIGSTOP; its liveliness token stays)
gets its robot stopped by the 0.3 s command watchdog, the others drive on, and it drives again
once it answers again."""

from __future__ import annotations

import os
import signal
import threading
import time

import pytest

from deploy.launch import LaunchConfig, launch
from tests.e2e.conftest import children_of
from tests.e2e.test_distributed import read_mcap

pytestmark = pytest.mark.slow


def _agent_pid(robot: str) -> int | None:
    for pid in children_of(os.getpid()):
        try:
            cmd = open(f"/proc/{pid}/cmdline", "rb").read().split(b"\0")
        except OSError:
            continue
        if b"agent" in cmd and robot.encode() in cmd:
            return pid
    return None


def test_stale_commands_stop_the_robot(tmp_path):
    record = tmp_path / "rt.mcap"
    result = {}
    cfg = LaunchConfig(scenario="random-4", seed=1, mode="realtime", policy="target", episodes=1, max_steps=70,
                       record=str(record), progress=False, log_dir=str(tmp_path / "logs"),
                       extra_world_args=["--no-early-stop"])
    runner = threading.Thread(target=lambda: result.setdefault("res", launch(cfg)))
    runner.start()
    deadline = time.monotonic() + 60
    pid = None
    while time.monotonic() < deadline and not (record.exists() and record.stat().st_size > 30_000):
        time.sleep(0.1)
    pid = _agent_pid("robot0")
    assert pid is not None
    frozen_at = time.time_ns()
    os.kill(pid, signal.SIGSTOP)
    time.sleep(1.5)
    os.kill(pid, signal.SIGCONT)
    resumed_at = time.time_ns()
    runner.join(120)
    res = result["res"]
    assert res.returncode == 0, res.log_dir
    topics = read_mcap(res.record)
    states = {m.sequence: (m.log_time, d) for m, d, _ in topics["hnrn/w0/robot0/state"]}
    others = {m.sequence: d for m, d, _ in topics["hnrn/w0/robot1/state"]}
    # While frozen (from 0.3 s + one tick after the freeze until the resume), robot0 stands still.
    frozen = [d for t, d in states.values() if frozen_at + 0.45e9 < t < resumed_at and d.status == 0]
    assert frozen and all(d.applied_v_mps == 0.0 and d.applied_w_rps == 0.0 for d in frozen)
    assert any(d.applied_v_mps != 0.0 for d in others.values())
    # Before the freeze and after it answers again, it drives.
    before = [d for t, d in states.values() if t < frozen_at and d.step > 2 and d.status == 0]
    after = [d for t, d in states.values() if t > resumed_at + 0.3e9 and d.status == 0]
    assert any(d.applied_v_mps != 0.0 for d in before)
    assert after and any(d.applied_v_mps != 0.0 for d in after)
    assert res.worlds[0]["deadline_misses"] > 0
    # Each step's slowest answer bounds its latencies, so the largest of them is the largest
    # latency of all: at least the p99.
    w = res.worlds[0]
    worst = w["latency_ms_worst_per_step"]
    assert worst["steps"] >= 20, worst
    assert 0 < worst["p50"] <= worst["p90"] <= worst["max"], worst
    assert worst["max"] >= w["latency_ms_p99"] >= w["latency_ms_p50"] > 0, (worst, w["latency_ms_p99"])
