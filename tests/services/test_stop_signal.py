"""SIGTERM/SIGINT must stop a service even when the signal lands inside its own stop.wait()."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

CHILD = """
import signal
from services.transport import stop_on_signals
stop = stop_on_signals()
handler = signal.getsignal(signal.SIGTERM)
with stop._cond:  # where the main thread is while it waits on the event
    handler(signal.SIGTERM, None)  # a handler calling stop.set() here waits for this lock forever
print(stop.wait(5.0))
"""


def test_signal_handler_sets_stop_while_the_event_lock_is_held():
    out = subprocess.run([sys.executable, "-c", CHILD], cwd=ROOT, capture_output=True, text=True, timeout=30)
    assert out.returncode == 0 and out.stdout.strip() == "True", out.stderr


CHILD_ALSO = """
import os, signal, threading
from services.transport import stop_on_signals
wake = threading.Event()
stop = stop_on_signals(also=wake)
os.kill(os.getpid(), signal.SIGTERM)
print(wake.wait(5.0), stop.wait(5.0))
"""


def test_signal_sets_the_also_event_with_stop():
    """An agent's main thread sleeps on `also` (its wake-up event), not on stop."""
    out = subprocess.run([sys.executable, "-c", CHILD_ALSO], cwd=ROOT, capture_output=True, text=True, timeout=30)
    assert out.returncode == 0 and out.stdout.strip() == "True True", out.stderr
