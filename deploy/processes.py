"""Stopping a child that runs in its own process group (started with start_new_session=True)."""

from __future__ import annotations

import os
import signal
import subprocess

STACK_DUMP_WAIT_S = 1.0
"""How long a hung child gets to write its stacks before the SIGKILL."""


def signal_group(proc: subprocess.Popen, sig: int) -> None:
    """Send `sig` to the child's whole group; a group already gone is not an error."""
    try:
        os.killpg(proc.pid, sig)
    except ProcessLookupError:
        pass


def stop_process_group(proc: subprocess.Popen, timeout_s: float) -> int | None:
    """SIGTERM the group, SIGKILL it after `timeout_s`; returns the exit code. Before the SIGKILL
    the child gets SIGUSR1: a service (`services.main`) then dumps its threads' stacks to its log."""
    if proc.poll() is None:
        signal_group(proc, signal.SIGTERM)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            try:
                os.kill(proc.pid, signal.SIGUSR1)
                proc.wait(STACK_DUMP_WAIT_S)
            except (ProcessLookupError, subprocess.TimeoutExpired):
                pass
            signal_group(proc, signal.SIGKILL)
            proc.wait()
    return proc.returncode
