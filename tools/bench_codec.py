"""`hnrn bench codec`: why `services/wire.py` exists. A 360-beam RobotState (the agent's
message of every step) with its ranges as raw bytes (`services.wire`) vs protobuf alone
(360 Python floats each way), in microseconds per message:

- warm: the median of many calls in a row (caches hot, what a micro-benchmark shows);
- cold: the median of single calls each after a pause (`--gap-ms`), the way an agent meets
  them: one state and one command per 100 ms step, caches cooled by everything in between.

Both sides return the same value (the decode includes the same validation), so the figures
compare the wire code only.
"""

from __future__ import annotations

import json
import statistics
import time

import numpy as np

N_BEAMS = 360


def _sample_state():
    from services import messages as msg

    ranges = np.random.default_rng(0).uniform(0.12, 3.5, N_BEAMS)
    return msg.RobotState(1_700_000_000, 123, 4, "robot7", 1.25, -2.5, 0.3, 0.5, -0.25, 4.0, -4.0, 0.225,
                          msg.STATUS_ACTIVE, 3.5, False, 7, 0.5, -0.25, ranges)


def cases() -> dict:
    """name -> (hand-written, protobuf alone): zero-argument callables giving the same result."""
    from services import messages as msg

    s = _sample_state()
    key = "hnrn/w/robot7/state"
    payload = msg.encode_state(s)
    values = [getattr(s, name) for name in msg.RobotState.__dataclass_fields__]
    head = {name: getattr(s, name) for name in msg.RobotState.__dataclass_fields__ if name != "ranges"}

    def state_by_protobuf() -> bytes:
        return msg.RobotStatePb(**head, ranges=s.ranges.tolist(), schema_version=msg.SCHEMA_VERSION).SerializeToString()

    assert state_by_protobuf() == payload
    return {
        "state_decode": (lambda: msg.decode_state(payload, key, robot="robot7", n_beams=N_BEAMS),
                         lambda: msg.decode_state(payload, key, robot="robot7")),
        "state_encode": (lambda: msg.encode_state_values(*values), state_by_protobuf),
    }


def _warm_us(fn, calls: int) -> float:
    for _ in range(100):
        fn()
    runs = []
    for _ in range(5):
        t0 = time.perf_counter_ns()
        for _ in range(calls):
            fn()
        runs.append((time.perf_counter_ns() - t0) / calls / 1e3)
    return statistics.median(runs)


def _cold_us(fns, samples: int, gap_s: float) -> list[float]:
    """Each function once per round, after a pause and some unrelated work that evicts caches."""
    scratch = np.zeros(4 * 1024 * 1024 // 8)
    times: list[list[float]] = [[] for _ in fns]
    for _ in range(samples):
        for i, fn in enumerate(fns):
            time.sleep(gap_s)
            scratch += 1.0  # 4 MB through the caches, as the rest of a step would
            t0 = time.perf_counter_ns()
            fn()
            times[i].append((time.perf_counter_ns() - t0) / 1e3)
    return [statistics.median(t) for t in times]


def add_arguments(p) -> None:
    p.add_argument("--calls", type=int, default=2000, help="calls per warm run (default: %(default)s)")
    p.add_argument("--samples", type=int, default=60, help="single calls per cold figure (default: %(default)s)")
    p.add_argument("--gap-ms", type=float, default=20.0, help="pause before each cold call (default: %(default)s)")


def run(args) -> int:
    from hnrn_core.errors import UserError

    if args.calls < 1 or args.samples < 1 or args.gap_ms < 0:
        raise UserError("--calls and --samples must be >= 1 and --gap-ms >= 0")
    report = {"n_beams": N_BEAMS, "unit": "us per message", "gap_ms": args.gap_ms}
    for name, (hand, protobuf) in cases().items():
        cold_hand, cold_pb = _cold_us((hand, protobuf), args.samples, args.gap_ms / 1e3)
        warm_hand, warm_pb = _warm_us(hand, args.calls), _warm_us(protobuf, args.calls)
        report[name] = {"hand_warm": round(warm_hand, 2), "protobuf_warm": round(warm_pb, 2),
                        "hand_cold": round(cold_hand, 2), "protobuf_cold": round(cold_pb, 2)}
    print(json.dumps(report))
    return 0
