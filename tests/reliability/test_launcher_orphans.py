"""`hnrn launch` interrupted or killed: no process of the run survives.

Every process of the run inherits a tag in its environment; after the launcher is gone, /proc
is scanned for it (whatever process group or parent a child ended up with)."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest

from tests.reliability.procs import kill_tagged, new_tag, pids_with_tag, tagged_env, wait_no_tagged

pytestmark = pytest.mark.slow


def _start_launch(tmp_path, tag):
    # Episodes until a 120 s duration: the signal must come while the run is still going (one
    # random-4 episode of the target controller ends after 9 s, which a loaded host could reach
    # before the recording is under way: the launcher then exited 0 on its own).
    argv = [sys.executable, "-m", "tools.cli", "launch", "--scenario", "random-4", "--policy", "target", "--mode",
            "realtime", "--episodes", "0", "--duration", "120", "--record", str(tmp_path / "run.mcap"), "--no-progress",
            "--log-dir", str(tmp_path / "logs")]
    # SIGINT back to its default in the child: a test run from a background job inherits it
    # ignored, and Python then leaves it ignored (the launcher would never see the Ctrl-C).
    return subprocess.Popen(argv, env=tagged_env(tag), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            start_new_session=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def _wait_running(proc, tag, record, timeout: float = 90.0) -> None:
    """Until the run is stepping: the recorder has flushed a few chunks of it."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.stdout.read().decode(errors="replace")
        if record.exists() and record.stat().st_size > 20_000:
            return
        time.sleep(0.1)
    raise AssertionError(f"the run did not start stepping ({len(pids_with_tag(tag))} processes up)")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL], ids=["ctrl-c", "kill-9"])
def test_no_orphans_after_launcher_dies(tmp_path, sig):
    tag = new_tag()
    proc = _start_launch(tmp_path, tag)
    try:
        _wait_running(proc, tag, tmp_path / "run.mcap")
        assert len(pids_with_tag(tag)) == 8  # launcher, router, recorder, world, 4 agents
        proc.send_signal(sig)
        rc = proc.wait(30)
        survivors = wait_no_tagged(tag, timeout=20.0)
        assert survivors == [], f"orphans after {sig.name}: {survivors}"
        if sig == signal.SIGINT:
            assert rc == 130
        # either way the recorder was stopped, not killed: its file is complete (has a summary)
        from mcap.reader import make_reader

        with open(tmp_path / "run.mcap", "rb") as f:
            summary = make_reader(f).get_summary()
        assert summary is not None and summary.statistics.message_count > 0
    finally:
        kill_tagged(tag)
        if proc.poll() is None:
            proc.kill()
            proc.wait()
