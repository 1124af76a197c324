"""The agent's main thread sleeps until input is rejected or a stop comes (no periodic wake-ups),
and still reports every rejection on its diagnostics key, at most once per period."""

from __future__ import annotations

import threading
import time

from services import messages as msg
from services.agent import Agent, AgentConfig
from services.input_guard import InputGuard


class _Pub:
    def __init__(self):
        self.sent: list[msg.Diagnostics] = []

    def put(self, payload, attachment=None):
        self.sent.append(msg.decode_diagnostics(payload, "hnrn/w0/robot2/diagnostics"))


def _agent(period_s: float) -> Agent:
    """The reporting half of an Agent (no session: `run` and `report` only touch these)."""
    a = object.__new__(Agent)
    a.cfg = AgentConfig(robot="robot2", diagnostics_every_s=period_s)
    a.stop, a._wake, a._poll_stop_s = threading.Event(), threading.Event(), None
    a.guard = InputGuard("agent robot2", log=lambda line: None, on_reject=a._wake.set)
    a._reported_total, a._reported_at = 0, -float("inf")
    a._last_stamp, a.weight_version, a.steps_answered = (0, 0, 0), 0, 0
    a.diag_pub = _Pub()
    return a


def _until(cond, timeout_s: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.01)
    return cond()


def test_guard_calls_on_reject_after_counting():
    seen = []
    g = InputGuard("x", log=lambda line: None)
    g.on_reject = lambda: seen.append(g.snapshot()["rejected_total"])
    g.reject("truncated", "k", "d")
    g.reject("size", "k", "d")
    g.ok()
    assert seen == [1, 2]


def test_rejections_wake_the_reporter_and_every_count_is_reported():
    a = _agent(period_s=0.3)
    t = threading.Thread(target=a.run, daemon=True)
    t.start()
    time.sleep(0.2)
    assert a.diag_pub.sent == []  # nothing rejected: nothing reported
    for kind in ("truncated", "size", "size"):
        a.guard.reject(kind, "hnrn/w0/robot2/state", "test")
    assert _until(lambda: a.diag_pub.sent and a.diag_pub.sent[-1].rejected_total == 3)
    assert a.diag_pub.sent[-1].rejected == {"truncated": 1, "size": 2}
    assert len(a.diag_pub.sent) <= 2  # a burst within one period: at most the first and one more
    a.guard.reject("nonfinite", "hnrn/w0/robot2/state", "test")
    assert _until(lambda: a.diag_pub.sent[-1].rejected_total == 4)
    a.stop.set()
    a._wake.set()  # what stop_on_signals(also=wake) does on SIGTERM
    t.join(10)
    assert not t.is_alive()


def test_stop_ends_a_reporter_waiting_out_its_period():
    a = _agent(period_s=60.0)
    a._reported_at = time.monotonic()  # just reported: the next one would wait a minute
    t = threading.Thread(target=a.run, daemon=True)
    t.start()
    a.guard.reject("truncated", "hnrn/w0/robot2/state", "test")
    time.sleep(0.1)
    a.stop.set()
    t.join(10)
    assert not t.is_alive() and a.diag_pub.sent == []


def test_without_a_wake_event_a_stop_alone_still_ends_run():
    """An Agent built without `wake` (nothing sets it on a stop) looks at stop once per period."""
    a = _agent(period_s=0.2)
    a._poll_stop_s = a.cfg.diagnostics_every_s
    t = threading.Thread(target=a.run, daemon=True)
    t.start()
    time.sleep(0.1)
    a.stop.set()
    t.join(10)
    assert not t.is_alive() and a.diag_pub.sent == []
