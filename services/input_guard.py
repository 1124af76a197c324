"""Bad input at a service's door: rejected, counted, reported, never applied.

A service passes every received payload through its decoder; whatever the decoder refuses (or a
check below refuses) goes to `InputGuard.reject(kind, key, detail)`, which counts it per kind,
writes ONE log line the first time a kind is seen (then one summary line per `log_every_s`, so a
flood cannot flood the log), and keeps a snapshot that the service publishes on its diagnostics
key. `InputGuard.admit(key)` is a per-key token bucket: a sender exceeding `rate_hz` (with a burst
allowance) has the excess dropped as kind "flood", so it cannot starve the others.

Kinds used across services: truncated, schema, size, nonfinite, range, unknown_robot, wrong_key,
oversize, flood, stale.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections import Counter
from typing import Callable

import numpy as np


class BadInput(ValueError):
    """A payload that must not be applied; `kind` is one of the module's kinds."""

    def __init__(self, kind: str, detail: str):
        super().__init__(f"{kind}: {detail}")
        self.kind = kind
        self.detail = detail


def check_vector(values, size: int, limit: float, what: str) -> np.ndarray:
    """`values` as a float64 vector of `size` finite entries with |x| <= limit, else BadInput."""
    a = np.asarray(values, dtype=np.float64).reshape(-1)
    if a.size != size:
        raise BadInput("size", f"{what} has {a.size} values, expected {size}")
    if not np.isfinite(a).all():
        raise BadInput("nonfinite", f"{what} contains NaN or infinite values")
    if limit is not None and np.abs(a).max(initial=0.0) > limit:
        raise BadInput("range", f"{what} magnitude {np.abs(a).max():.3g} exceeds {limit:g}")
    return a


class InputGuard:
    """Counters, rate limits and rate-limited log lines of one service's rejected input."""

    def __init__(self, service: str, rate_hz: float = 200.0, burst: int = 50, log_every_s: float = 10.0,
                 log: Callable[[str], None] | None = None, clock: Callable[[], float] = time.monotonic,
                 on_reject: Callable[[], None] | None = None):
        """`on_reject` is called after each rejection is counted (an agent wakes its reporter)."""
        self.service = service
        self.rate_hz = float(rate_hz)
        self.burst = float(burst)
        self.log_every_s = log_every_s
        self.log = log or (lambda line: print(line, file=sys.stderr, flush=True))
        self.clock = clock
        self.rejected: Counter = Counter()
        self.accepted = 0
        self._buckets: dict[str, tuple[float, float]] = {}
        self._last_summary = -math.inf
        self._logged_kinds: set[str] = set()
        self._lock = threading.Lock()
        self.on_reject = on_reject

    def admit(self, key: str) -> bool:
        """Token bucket per key; False (and a "flood" count) when the sender is over its rate."""
        now = self.clock()
        with self._lock:
            tokens, last = self._buckets.get(key, (self.burst, now))
            tokens = min(self.burst, tokens + (now - last) * self.rate_hz)
            if tokens < 1.0:
                self._buckets[key] = (tokens, now)
                flood = True
            else:
                self._buckets[key] = (tokens - 1.0, now)
                flood = False
        if flood:
            self.reject("flood", key, f"more than {self.rate_hz:g} messages/s")
        return not flood

    def ok(self) -> None:
        self.accepted += 1

    def reject(self, kind: str, key: str, detail: str) -> None:
        with self._lock:
            self.rejected[kind] += 1
            first = kind not in self._logged_kinds
            self._logged_kinds.add(kind)
            now = self.clock()
            summary = not first and now - self._last_summary >= self.log_every_s
            if summary or first:
                self._last_summary = now
            counts = dict(self.rejected)
        if first:
            self.log(f"{self.service}: rejected {kind} on {key}: {detail} (further ones are counted on the diagnostics key)")
        elif summary:
            self.log(f"{self.service}: rejected so far {counts}")
        if self.on_reject is not None:
            self.on_reject()

    def snapshot(self) -> dict:
        """What the diagnostics key carries."""
        with self._lock:
            return {"service": self.service, "accepted": self.accepted, "rejected": dict(self.rejected),
                    "rejected_total": sum(self.rejected.values())}
