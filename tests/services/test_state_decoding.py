"""A state's ranges read as raw bytes (`services.wire`, when the agent names `n_beams`) against
protobuf's own parse of the whole payload.

Whatever the fast path accepts must be exactly protobuf's state; whatever protobuf rejects it
must reject too. Payloads not laid out as the encoder writes them simply take protobuf's path."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from services import messages as msg
from services import wire

KEY = "hnrn/w0/robot1/state"
BEAMS = 360

floats = st.floats(allow_nan=True, allow_infinity=True) | st.sampled_from([0.0, -0.0, 1e-310, -1.5, 0.225, 3.5])
heads = st.fixed_dictionaries({"robot": st.sampled_from(["robot1", "robot2", "rob", ""])}, optional={
    "stamp_ns": st.integers(0, 2 ** 64 - 1), "step": st.integers(0, 2 ** 32 - 1),
    "episode": st.integers(0, 2 ** 32 - 1), "x": floats, "y": floats, "yaw": floats, "v_mps": floats,
    "w_rps": floats, "goal_x": floats, "goal_y": floats, "radius_m": floats, "status": st.integers(0, 5),
    "range_max_m": floats, "final": st.booleans(), "seed": st.integers(0, 2 ** 64 - 1),
    "applied_v_mps": floats, "applied_w_rps": floats,
})


def payload(head: dict, ranges: np.ndarray) -> bytes:
    fields = {"radius_m": 0.225, "range_max_m": 3.5, **head}
    return wire.with_ranges(msg.RobotStatePb(schema_version=msg.SCHEMA_VERSION, **fields).SerializeToString(), ranges)


def decode(data: bytes, n_beams: int | None):
    try:
        return msg.decode_state(data, KEY, n_beams=n_beams)
    except msg.DecodeError as exc:
        return exc.reason


def same(fast, plain) -> bool:
    if isinstance(fast, str) or isinstance(plain, str):
        return isinstance(fast, str) and isinstance(plain, str)
    if fast.ranges.size != BEAMS:
        return False
    return (np.array_equal(fast.ranges.view(np.uint64), plain.ranges.view(np.uint64))
            and msg.RobotState(**{**plain.__dict__, "ranges": None}) == msg.RobotState(**{**fast.__dict__, "ranges": None}))


@settings(max_examples=300, deadline=None)
@given(heads, st.data())
def test_a_state_reads_as_protobuf_reads_it(head, data):
    ranges = np.asarray(data.draw(st.lists(st.floats(0.0, 3.5) | floats, min_size=BEAMS, max_size=BEAMS)))
    raw = payload(head, ranges)
    assert wire.split_ranges(raw, BEAMS) is not None  # the fast path is taken
    fast, plain = decode(raw, BEAMS), decode(raw, None)
    assert same(fast, plain), (fast, plain)


@settings(max_examples=400, deadline=None)
@given(heads, st.data())
def test_a_corrupted_state_is_refused_or_read_as_protobuf_reads_it(head, data):
    """Flipped, dropped and inserted bytes, anywhere: where protobuf refuses the payload the
    fast path refuses it; where the fast path answers, the answer is protobuf's."""
    raw = bytearray(payload(head, np.linspace(0.1, 3.4, BEAMS)))
    for _ in range(data.draw(st.integers(1, 3))):
        op = data.draw(st.sampled_from(["flip", "drop", "insert", "cut"]))
        at = data.draw(st.integers(0, len(raw)))
        if op == "flip" and at < len(raw):
            raw[at] ^= data.draw(st.integers(1, 255))
        elif op == "drop" and at < len(raw):
            del raw[at]
        elif op == "insert":
            raw.insert(at, data.draw(st.integers(0, 255)))
        elif op == "cut":
            del raw[at:]
    raw = bytes(raw)
    fast, plain = decode(raw, BEAMS), decode(raw, None)
    if not isinstance(fast, str):
        assert not isinstance(plain, str) and same(fast, plain)
    if isinstance(plain, str):
        assert isinstance(fast, str)


@pytest.mark.parametrize("name, extra", [
    ("ranges in the head too", msg.RobotStatePb(ranges=[1.0]).SerializeToString()),
    ("unknown field 21", b"\xa8\x01\x05"),
    ("schema version 2", msg.RobotStatePb(schema_version=2).SerializeToString()),
])
def test_a_head_the_fast_path_does_not_take_reads_as_protobuf_reads_it(name, extra):
    head = msg.RobotStatePb(robot="robot1", radius_m=0.2, range_max_m=3.5, schema_version=msg.SCHEMA_VERSION)
    raw = wire.with_ranges(head.SerializeToString() + extra, np.full(BEAMS, 1.0))
    fast, plain = decode(raw, BEAMS), decode(raw, None)
    if isinstance(plain, str) or plain.ranges.size == BEAMS:
        assert same(fast, plain), name
    else:
        assert fast == "size", name  # protobuf merges the two ranges fields: 361 beams


def test_decode_state_reads_the_same_state_either_way():
    """A whole state (its fields and 360 ranges): the raw view and protobuf's give one RobotState."""
    rng = np.random.default_rng(3)
    s = msg.RobotState(2 ** 40 + 7, 12, 3, "robot7", 1.25, -2.5, math.pi / 3, 0.5, -0.25, 4.0, -4.0, 0.225, 1, 3.5,
                       False, 2 ** 63 + 5, 0.4, -0.0, rng.uniform(0, 3.5, 360))
    data = msg.encode_state(s)
    assert data == msg.RobotStatePb(**{k: v for k, v in s.__dict__.items() if k != "ranges"},
                                    ranges=s.ranges.tolist(), schema_version=msg.SCHEMA_VERSION).SerializeToString()
    fast = msg.decode_state(data, "hnrn/w0/robot7/state", robot="robot7", n_beams=360)
    plain = msg.decode_state(data, "hnrn/w0/robot7/state", robot="robot7")  # no n_beams: protobuf alone
    assert fast == msg.RobotState(**{**plain.__dict__, "ranges": fast.ranges})
    assert np.array_equal(fast.ranges, s.ranges) and fast.ranges.flags.writeable
