"""A service that does not stop on SIGTERM is not just killed: its stacks land in its log first."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time

from deploy.supervisor import stop_process_group
from services.transport import free_port

IGNORES_SIGTERM = ("import faulthandler, signal, time\n"
                   "faulthandler.register(signal.SIGUSR1, all_threads=True)\n"
                   "signal.signal(signal.SIGTERM, signal.SIG_IGN)\n"
                   "print('ready', flush=True)\n"
                   "def stuck_here():\n"
                   "    time.sleep(120)\n"
                   "stuck_here()\n")


def _wait_for(path, text, timeout_s=30.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if text in path.read_text(errors="replace"):
            return
        time.sleep(0.05)
    raise AssertionError(f"{text!r} not in {path.read_text(errors='replace')!r}")


def _wait_listening(port, proc, log, timeout_s=60.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert proc.poll() is None, log.read_text()
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
            return
        except OSError:
            time.sleep(0.05)
    raise AssertionError(f"the router did not listen on {port}: {log.read_text()}")


def test_stop_of_a_hung_child_dumps_its_stacks_then_kills_it(tmp_path):
    log = tmp_path / "child.log"
    with open(log, "w") as f:
        proc = subprocess.Popen([sys.executable, "-c", IGNORES_SIGTERM], stdout=f, stderr=subprocess.STDOUT,
                                start_new_session=True)
    _wait_for(log, "ready")
    code = stop_process_group(proc, timeout_s=0.5)
    assert code == -signal.SIGKILL
    text = log.read_text()
    assert "stuck_here" in text and ("Current thread" in text or "Thread 0x" in text), text


def test_services_dump_their_stacks_on_sigusr1_and_keep_running(tmp_path):
    log = tmp_path / "router.log"
    port = free_port()
    with open(log, "w") as f:
        proc = subprocess.Popen([sys.executable, "-m", "services.main", "router", "--listen", f"tcp/127.0.0.1:{port}"],
                                stdout=f, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        _wait_listening(port, proc, log)  # past the interpreter's start, into the service
        proc.send_signal(signal.SIGUSR1)
        _wait_for(log, "File ")
        assert "services/router.py" in log.read_text() or "services/main.py" in log.read_text()
        assert proc.poll() is None  # a dump, not a crash
    finally:
        assert stop_process_group(proc, timeout_s=10) == 0, log.read_text()
