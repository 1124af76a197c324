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


CHILD_INBOX = """
import os, queue, signal, sys, threading, time
from services.transport import inbox_queue
# a handler that runs past the wait's deadline: what a SIGTERM does when it lands in the last
# microseconds of an idle service's 0.2 s inbox wait
signal.signal(signal.SIGUSR1, lambda *_: time.sleep(0.3))
inbox = {"service": inbox_queue, "simple": queue.SimpleQueue}[sys.argv[1]]()
threading.Timer(0.05, os.kill, (os.getpid(), signal.SIGUSR1)).start()
start = time.monotonic()
try:
    inbox.get(timeout=0.2)
except queue.Empty:
    print(f"empty after {time.monotonic() - start:.2f} s")
"""


def inbox_wait(kind: str):
    """(return code, stdout) of a child waiting 0.2 s on an empty inbox of `kind`, a signal's
    handler running past the deadline; None when the wait did not end within 5 s."""
    try:
        out = subprocess.run([sys.executable, "-c", CHILD_INBOX, kind], cwd=ROOT, capture_output=True, text=True,
                             timeout=5)
    except subprocess.TimeoutExpired:
        return None
    return out.returncode, out.stdout.strip()


def test_a_services_inbox_wait_ends_when_a_signal_handler_ran_past_its_deadline():
    got = inbox_wait("service")
    assert got is not None, "the inbox wait outlived its deadline: a SIGTERMed idle service would hang"
    assert got[0] == 0 and got[1].startswith("empty after"), got
    assert 0.3 <= float(got[1].split()[2]) < 5.0, got


def test_the_c_simple_queue_is_why_services_do_not_use_it():
    """CPython's C SimpleQueue waits forever here (3.11); should a fixed interpreter end the
    wait, `inbox_queue` may go back to it."""
    got = inbox_wait("simple")
    assert got is None or got[0] == 0, got
    if got is not None:
        import pytest

        pytest.skip(f"this interpreter's SimpleQueue ends the wait ({got[1]})")
