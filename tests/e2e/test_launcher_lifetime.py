"""`hnrn launch` interrupted (Ctrl-C) or killed (SIGKILL): no child process survives."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from tests.e2e.conftest import children_of

pytestmark = pytest.mark.slow


def start_launcher(tmp_path):
    cmd = [sys.executable, "-m", "tools.cli", "launch", "--scenario", "circle-4", "--policy", "target",
           "--mode", "realtime", "--episodes", "0", "--duration", "120", "--no-progress",
           "--record", str(tmp_path / "run.mcap"), "--log-dir", str(tmp_path / "logs")]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:  # running = world log shows it is stepping (4 agents + router + ...)
        kids = children_of(proc.pid)
        if len(kids) >= 7 and (tmp_path / "run.mcap").exists() and (tmp_path / "run.mcap").stat().st_size > 4096:
            return proc, kids
        time.sleep(0.2)
    proc.kill()
    raise AssertionError(f"launcher did not come up: {proc.stdout.read().decode(errors='replace')[-2000:]}")


def wait_gone(pids, timeout_s=20.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        alive = [p for p in pids if os.path.exists(f"/proc/{p}") and open(f"/proc/{p}/stat").read().split(")")[-1].split()[0] != "Z"]
        if not alive:
            return []
        time.sleep(0.1)
    return alive


def test_ctrl_c_stops_everything_and_finishes_the_recording(tmp_path):
    proc, kids = start_launcher(tmp_path)
    os.kill(proc.pid, signal.SIGINT)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130, out.decode(errors="replace")
    assert wait_gone(kids) == []
    from mcap.reader import make_reader

    with open(tmp_path / "run.mcap", "rb") as f:  # finished properly: the summary is there
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics.message_count > 0


def test_sigkill_of_the_launcher_takes_the_children_down(tmp_path):
    proc, kids = start_launcher(tmp_path)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    assert wait_gone(kids) == []
