"""The one piece of hand-written protobuf wire code: a state's ranges as raw bytes.

RobotState's last field is its scan, 360 doubles packed (tag, byte length, little-endian
doubles). Protobuf alone turns them into 360 Python floats each way; here they go on and off
the wire as one bytes object viewed by numpy. The payload is byte for byte what protobuf writes
(tests/services/test_state_decoding.py compares both ways on random and corrupted payloads);
anything not laid out like that takes protobuf's own parse.

Why it is kept, and why nothing else is: `hnrn bench codec` (tools/bench_codec.py) measures it
against protobuf alone: the whole decode_state ~20 us less per state on cold caches (~140 vs
~160 us), the encode half the time warm (~12 vs ~25 us). The state's other fields and the
CmdVel go through protobuf: read or written by hand they saved ~5 us cold at best and cost
more warm, not worth a second parser to keep equal to protobuf's.
"""

from __future__ import annotations

import numpy as np

from services.schemas import RobotStatePb

_WIRE_LENGTH_DELIMITED = 2
RANGES_FIELD = RobotStatePb.DESCRIPTOR.fields_by_name["ranges"]
assert RANGES_FIELD.number == max(f.number for f in RobotStatePb.DESCRIPTOR.fields)  # the payload's last bytes
LITTLE_ENDIAN = np.dtype(np.float64) == np.dtype("<f8")


def varint(n: int) -> bytes:
    out = bytearray()
    while True:
        b, n = n & 0x7F, n >> 7
        out.append(b | 0x80 if n else b)
        if not n:
            return bytes(out)


_RANGES_TAG = varint(RANGES_FIELD.number << 3 | _WIRE_LENGTH_DELIMITED)
_TAILS: dict[int, bytes] = {}
"""n_beams -> the bytes that precede that many packed ranges (tag + length), made once."""


def ranges_tail(n_beams: int) -> bytes:
    tail = _TAILS.get(n_beams)
    if tail is None:
        tail = _TAILS.setdefault(n_beams, _RANGES_TAG + varint(8 * n_beams))
    return tail


def with_ranges(head: bytes, ranges: np.ndarray | None) -> bytes:
    """A state's other fields (as protobuf wrote them) followed by its ranges, packed."""
    if ranges is None:
        return head
    raw = np.ascontiguousarray(ranges, dtype="<f8").tobytes()
    if not raw:
        return head
    return head + ranges_tail(len(raw) // 8) + raw


def split_ranges(data: bytes, n_beams: int) -> int | None:
    """Where the packed ranges' tag starts when `data` ends in exactly `n_beams` of them, else None."""
    tail = ranges_tail(n_beams)
    start = len(data) - 8 * n_beams - len(tail)
    return start if start >= 0 and data.startswith(tail, start) else None


def ranges_view(data: bytes, start: int, n_beams: int) -> np.ndarray:
    """The ranges that follow their tag at `start`, as float64: one copy into a writable
    buffer, viewed (not a read-only view + astype)."""
    raw = bytearray(memoryview(data)[start + len(ranges_tail(n_beams)):])
    return np.frombuffer(raw, dtype=np.float64) if LITTLE_ENDIAN else np.frombuffer(raw, "<f8").astype(np.float64)
