"""The hand-written reader of a state's head (`services.wire.state_head_values`) against protobuf.

Whatever it accepts must parse to exactly protobuf's values; whatever protobuf rejects it must
decline (then `decode_state` lets protobuf parse it and raise). It may decline more than that:
those payloads simply take the protobuf path."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from services import messages as msg
from services import wire

HEAD = wire.STATE_HEAD
NAMES = [f.name for f in HEAD]


def protobuf_values(data: bytes):
    """The head's values as protobuf parses `data`, or None where it rejects it or the result is
    not a head `decode_state` reads the fast way (ranges inside, another schema version)."""
    m = msg.RobotStatePb()
    try:
        m.ParseFromString(data)
    except Exception:
        return None
    if len(m.ranges) or m.schema_version != msg.SCHEMA_VERSION:
        return None
    return [getattr(m, name) for name in NAMES]


def same(a, b) -> bool:
    """Equal values, a float's bits included (-0.0 is not 0.0, NaN equals NaN)."""
    if len(a) != len(b):
        return False
    for x, y in zip(a, b):
        if isinstance(x, float) or isinstance(y, float):
            if struct.pack("<d", x) != struct.pack("<d", y):
                return False
        elif type(x) is not type(y) or x != y:
            return False
    return True


def head_bytes(**values) -> bytes:
    return msg.RobotStatePb(schema_version=msg.SCHEMA_VERSION, **values).SerializeToString()


floats = st.floats(allow_nan=True, allow_infinity=True) | st.sampled_from([0.0, -0.0, 1e-310, -1.5])
heads = st.fixed_dictionaries({}, optional={
    "stamp_ns": st.integers(0, 2 ** 64 - 1), "step": st.integers(0, 2 ** 32 - 1),
    "episode": st.integers(0, 2 ** 32 - 1), "robot": st.text(max_size=12),
    "x": floats, "y": floats, "yaw": floats, "v_mps": floats, "w_rps": floats, "goal_x": floats,
    "goal_y": floats, "radius_m": floats, "status": st.integers(0, 2 ** 32 - 1), "range_max_m": floats,
    "final": st.booleans(), "seed": st.integers(0, 2 ** 64 - 1), "applied_v_mps": floats, "applied_w_rps": floats,
})


@settings(max_examples=300, deadline=None)
@given(heads)
def test_every_head_protobuf_writes_reads_back_as_protobuf_reads_it(values):
    data = head_bytes(**values)
    fast = wire.state_head_values(data, len(data))
    assert fast is not None
    assert same(fast, protobuf_values(data))


@settings(max_examples=600, deadline=None)
@given(heads, st.data())
def test_a_corrupted_head_is_declined_or_read_as_protobuf_reads_it(values, data):
    """Flipped, dropped and inserted bytes: where protobuf fails, the reader declines; where the
    reader answers, the answer is protobuf's."""
    raw = bytearray(head_bytes(**values))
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
    fast = wire.state_head_values(raw, len(raw))
    if fast is not None:
        assert same(fast, protobuf_values(raw))


@pytest.mark.parametrize("name, data", [
    ("unknown field 21", head_bytes(robot="robot1") + b"\xa8\x01\x05"),
    ("x as a varint (another wire type)", head_bytes(robot="robot1") + b"\x28\x05"),
    ("status beyond uint32", head_bytes(robot="robot1") + b"\x68" + wire.varint(2 ** 32)),
    ("final = 2", head_bytes(robot="robot1") + b"\x78\x02"),
    ("robot not UTF-8", head_bytes() + b"\x22\x02\xff\xfe"),
    ("string running past the end", head_bytes() + b"\x22\x09robot"),
    ("double cut short", head_bytes(robot="robot1") + b"\x29\x00\x00"),
    ("varint cut short", head_bytes(robot="robot1") + b"\x10\x80"),
    ("ranges in the head", head_bytes(robot="robot1", ranges=[1.0])),
    ("schema version 2", msg.RobotStatePb(robot="robot1", schema_version=2).SerializeToString()),
    ("schema version missing", msg.RobotStatePb(robot="robot1").SerializeToString()),
])
def test_the_reader_declines_what_it_does_not_take(name, data):
    assert wire.state_head_values(data, len(data)) is None, name


def test_the_last_of_a_repeated_field_wins_and_non_canonical_varints_read_as_protobuf():
    data = head_bytes(robot="robot1", x=1.0) + b"\x29" + struct.pack("<d", 2.5) + b"\x10\x85\x80\x80\x00"
    fast = wire.state_head_values(data, len(data))
    assert same(fast, protobuf_values(data))
    assert fast[NAMES.index("x")] == 2.5 and fast[NAMES.index("step")] == 5


def test_decode_state_reads_the_same_state_either_way():
    """A whole state (head and 360 ranges): the fast head and protobuf's give one RobotState."""
    rng = np.random.default_rng(3)
    s = msg.RobotState(2 ** 40 + 7, 12, 3, "robot7", 1.25, -2.5, math.pi / 3, 0.5, -0.25, 4.0, -4.0, 0.225, 1, 3.5,
                       False, 2 ** 63 + 5, 0.4, -0.0, rng.uniform(0, 3.5, 360))
    data = msg.encode_state(s)
    start = len(data) - 8 * 360 - len(wire.ranges_tail(360))
    assert wire.state_head_values(data, start) is not None  # the fast path is taken
    fast = msg.decode_state(data, "hnrn/w0/robot7/state", robot="robot7", n_beams=360)
    plain = msg.decode_state(data, "hnrn/w0/robot7/state", robot="robot7")  # no n_beams: protobuf alone
    assert fast == msg.RobotState(**{**plain.__dict__, "ranges": fast.ranges})
    assert np.array_equal(fast.ranges, plain.ranges) and np.array_equal(fast.ranges, s.ranges)
    assert struct.pack("<d", fast.applied_w_rps) == struct.pack("<d", -0.0)
