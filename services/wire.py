"""Hand-written protobuf wire code for the two messages on every step's critical path.

An agent decodes one RobotState (360 ranges) and encodes one CmdVel per step, on cold caches
between steps, where each protobuf call and field read costs far more than in a warm loop.
So the 360 ranges go on and off the wire as raw bytes viewed by numpy, the state's head is
read by `state_head_values`, and a command is joined from bytes by `encode_cmd_vel_values`.
`tools/bench_codec.py` measures each against protobuf; the payloads are byte for byte what
protobuf writes and reads (tests/services/test_state_decoding.py and test_cmd_vel_encoding.py
compare them on random and corrupted input). Whatever this code does not take it hands back
(None, or protobuf's own path), so protobuf's errors stay the errors.
"""

from __future__ import annotations

import struct

import numpy as np

from services.schemas import BOOL, DOUBLE, SCHEMA_VERSION, STRING, UINT32, UINT64, CmdVelPb, RobotStatePb

_WIRE_VARINT, _WIRE_FIXED64, _WIRE_LENGTH = 0, 1, 2


def varint(n: int) -> bytes:
    out = bytearray()
    while True:
        b, n = n & 0x7F, n >> 7
        out.append(b | 0x80 if n else b)
        if not n:
            return bytes(out)


# --------------------------------------------------------------------------------------------
# RobotState: the head (every field but the ranges), then the ranges, packed, as the last field.

_RANGES_FIELD = RobotStatePb.DESCRIPTOR.fields_by_name["ranges"].number
assert _RANGES_FIELD < 32 and _RANGES_FIELD == max(f.number for f in RobotStatePb.DESCRIPTOR.fields)
_RANGES_TAG = varint(_RANGES_FIELD << 3 | _WIRE_LENGTH)
LITTLE_ENDIAN = np.dtype(np.float64) == np.dtype("<f8")

_STATE_TAILS: dict[int, bytes] = {}
"""n_beams -> the bytes that precede that many packed ranges (tag + length), made once."""


def ranges_tail(n_beams: int) -> bytes:
    tail = _STATE_TAILS.get(n_beams)
    if tail is None:
        tail = _STATE_TAILS.setdefault(n_beams, _RANGES_TAG + varint(8 * n_beams))
    return tail


def with_ranges(head: bytes, ranges: np.ndarray | None) -> bytes:
    """A state's head followed by its ranges as protobuf packs them (nothing for no ranges)."""
    if ranges is None:
        return head
    raw = np.ascontiguousarray(ranges, dtype="<f8").tobytes()
    if not raw:
        return head
    return head + ranges_tail(len(raw) // 8) + raw


STATE_HEAD = tuple(f for f in RobotStatePb.DESCRIPTOR.fields if f.number != _RANGES_FIELD)
"""RobotState's wire fields but the ranges, in number order: what `state_head_values` returns."""
_SCHEMA_SLOT = [f.name for f in STATE_HEAD].index("schema_version")
_DOUBLE = struct.Struct("<d")
_KIND_DOUBLE, _KIND_STRING, _KIND_BOOL = "double", "string", "bool"
_VARINT_LIMITS = {UINT32: 2 ** 32, UINT64: 2 ** 64}


def _head_tags() -> dict[int, tuple[int, object]]:
    """tag (field number << 3 | wire type) -> (slot in `STATE_HEAD`, kind): a double, a string,
    a bool, or the bound an unsigned varint must stay under."""
    tags = {}
    for slot, f in enumerate(STATE_HEAD):
        if f.type == DOUBLE:
            tags[f.number << 3 | _WIRE_FIXED64] = (slot, _KIND_DOUBLE)
        elif f.type == STRING:
            tags[f.number << 3 | _WIRE_LENGTH] = (slot, _KIND_STRING)
        elif f.type == BOOL:
            tags[f.number << 3 | _WIRE_VARINT] = (slot, _KIND_BOOL)
        else:
            tags[f.number << 3 | _WIRE_VARINT] = (slot, _VARINT_LIMITS[f.type])  # KeyError: a new type needs a kind here
    assert max(tags) < 1 << 14  # every tag fits in two bytes (the loop below reads no more)
    return tags


_HEAD_TAGS = _head_tags()
_HEAD_DEFAULTS = tuple(0.0 if f.type == DOUBLE else "" if f.type == STRING else False if f.type == BOOL else 0
                       for f in STATE_HEAD)


def state_head_values(data: bytes, end: int) -> list | None:
    """The values of `data[:end]`, a RobotState without ranges, as protobuf would parse them,
    or None for anything this reader does not take: then protobuf parses it (with its errors).

    What it takes is what the encoder writes: our fields with their own wire types (each
    omitted when zero, the last of a repeated one wins), unsigned varints within their type's
    range, bools 0 or 1, UTF-8 strings, and the current schema version."""
    values = list(_HEAD_DEFAULTS)
    tags, unpack = _HEAD_TAGS, _DOUBLE.unpack_from
    pos = 0
    while pos < end:
        tag = data[pos]
        pos += 1
        if tag & 0x80:
            if pos >= end or data[pos] & 0x80:
                return None
            tag = (tag & 0x7F) | data[pos] << 7
            pos += 1
        spec = tags.get(tag)
        if spec is None:  # another field, or one of ours with another wire type
            return None
        slot, kind = spec
        if kind is _KIND_DOUBLE:
            if pos + 8 > end:
                return None
            values[slot] = unpack(data, pos)[0]
            pos += 8
            continue
        value, shift = 0, 0
        while True:
            if pos >= end or shift > 63:
                return None
            b = data[pos]
            pos += 1
            value |= (b & 0x7F) << shift
            if not b & 0x80:
                break
            shift += 7
        if kind is _KIND_STRING:
            stop = pos + value
            if stop > end:
                return None
            try:
                values[slot] = data[pos:stop].decode("utf-8")
            except UnicodeDecodeError:
                return None
            pos = stop
        elif kind is _KIND_BOOL:
            if value > 1:
                return None
            values[slot] = value == 1
        elif value < kind:
            values[slot] = value
        else:
            return None
    if values[_SCHEMA_SLOT] != SCHEMA_VERSION:
        return None
    return values


def ranges_view(data: bytes, start: int) -> np.ndarray:
    """The packed doubles from `start` to the end as float64: one copy into a writable buffer,
    viewed (not a read-only view + astype)."""
    raw = bytearray(memoryview(data)[start:])
    return np.frombuffer(raw, dtype=np.float64) if LITTLE_ENDIAN else np.frombuffer(raw, "<f8").astype(np.float64)


# --------------------------------------------------------------------------------------------
# CmdVel.

_U32, _U64 = 2 ** 32, 2 ** 64
_CMD = CmdVelPb.DESCRIPTOR.fields_by_name


def _tag(name: str, wire_type: int) -> bytes:
    return varint(_CMD[name].number << 3 | wire_type)


_STAMP, _STEP, _EPISODE = _tag("stamp_ns", _WIRE_VARINT), _tag("step", _WIRE_VARINT), _tag("episode", _WIRE_VARINT)
_WEIGHTS, _COMPUTE = _tag("weight_version", _WIRE_VARINT), _tag("compute_us", _WIRE_VARINT)
_PACK_V = struct.Struct("<Bd")
_V_TAG, _W_TAG = _tag("v_mps", _WIRE_FIXED64)[0], _tag("w_rps", _WIRE_FIXED64)[0]
assert [f.name for f in CmdVelPb.DESCRIPTOR.fields][-1] == "schema_version"  # written last, below
_ZERO_DOUBLE = bytes(8)
_CMD_ROBOT: dict[str, bytes] = {}
"""robot id -> its CmdVel robot field as protobuf writes it (tag, length, UTF-8), made once; bounded."""
_CMD_TAIL = CmdVelPb(schema_version=SCHEMA_VERSION).SerializeToString()


def encode_cmd_vel_values(stamp_ns: int, step: int, episode: int, robot: str, v_mps: float, w_rps: float,
                          weight_version: int = 0, compute_us: int = 0) -> bytes:
    """A CmdVel from its values, byte for byte what protobuf writes: the fields in number order,
    each omitted when zero (proto3; a double when all its bits are zero, so -0.0 is written),
    varints for the integers, little-endian doubles. Anything unusual (a non-int or
    out-of-range integer, a non-float speed) goes through protobuf, with its errors."""
    compute_us = min(int(compute_us), _U32 - 1)
    if not (type(stamp_ns) is int and type(step) is int and type(episode) is int and type(weight_version) is int
            and type(v_mps) is float and type(w_rps) is float and 0 <= stamp_ns < _U64 and 0 <= step < _U32
            and 0 <= episode < _U32 and 0 <= weight_version < _U64 and 0 <= compute_us):
        return CmdVelPb(stamp_ns=stamp_ns, step=step, episode=episode, robot=robot, v_mps=v_mps, w_rps=w_rps,
                        weight_version=weight_version, compute_us=compute_us,
                        schema_version=SCHEMA_VERSION).SerializeToString()
    rb = _CMD_ROBOT.get(robot)
    if rb is None:
        rb = CmdVelPb(robot=robot).SerializeToString()
        if len(_CMD_ROBOT) < 4096:
            _CMD_ROBOT[robot] = rb
    out = [_STAMP + varint(stamp_ns) if stamp_ns else b"", _STEP + varint(step) if step else b"",
           _EPISODE + varint(episode) if episode else b"", rb]
    v = _PACK_V.pack(_V_TAG, v_mps)
    if v[1:] != _ZERO_DOUBLE:
        out.append(v)
    w = _PACK_V.pack(_W_TAG, w_rps)
    if w[1:] != _ZERO_DOUBLE:
        out.append(w)
    if weight_version:
        out.append(_WEIGHTS + varint(weight_version))
    if compute_us:
        out.append(_COMPUTE + varint(compute_us))
    out.append(_CMD_TAIL)
    return b"".join(out)
