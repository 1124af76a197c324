"""Every message of the distributed system: key builders, schemas, encode/decode.

The wire payload is what the recorder stores, so each key maps to exactly one message type
(`message_type_for_key`) whose schema the recorder registers in the MCAP file. Where a Foxglove
well-known schema fits it is used as is (LaserScan, PoseInFrame, SceneUpdate), so Foxglove draws
the run; the rest are small protobuf messages of our own (package `hnrn`, declared below as a
descriptor, no protoc needed), versioned by their full name (`hnrn.v1.*`).

Time: every message carries the simulation time `stamp_ns` (= tick * dt, an exact integer) and
the in-episode `step`; the Zenoh attachment repeats (stamp_ns, step, episode) in 16 bytes so the
recorder can set the MCAP publish_time/sequence without decoding payloads.

Decoding validates (schema, array sizes, finiteness, ranges, robot id) and raises `DecodeError`
with a short `reason` (the kinds of `services.input_guard`: truncated, schema, size, nonfinite,
range, unknown_robot, wrong_key, oversize), so a bad message is rejected and counted, never applied.
"""

from __future__ import annotations

import json
import math
import struct
from dataclasses import dataclass, field

import numpy as np
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.message import DecodeError as _PbDecodeError

from foxglove_schemas_protobuf.LaserScan_pb2 import LaserScan
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

from services.weights_verify import params_sha256

SCHEMA_VERSION = 1
WORLD_FRAME = "world"
MAX_PAYLOAD_BYTES = 8 * 1024 * 1024
"""Anything larger is rejected before parsing (actor weights are well below this)."""
MAX_ABS_VALUE = 1e6
"""Coordinates, velocities and rewards beyond this are nonsense, not data."""

STATUS_ACTIVE, STATUS_ARRIVED, STATUS_COLLIDED, STATUS_LOST = 0, 1, 2, 3
STATUS_NAMES = ("active", "arrived", "collided", "lost")


class DecodeError(ValueError):
    """A payload that must not be applied; `reason` is a short kind for counting."""

    def __init__(self, reason: str, detail: str, key: str = ""):
        self.reason = reason
        self.detail = detail
        self.key = key
        super().__init__(f"{key + ': ' if key else ''}{reason}: {detail}")


# --------------------------------------------------------------------------------------------
# Keys (SPEC 8): hnrn/<world>/<robot>/{scan,pose,goal,state,cmd_vel,experience,diagnostics,alive},
# hnrn/<world>/{clock,events,scene}, hnrn/<world>/learner/actor.

ROBOT_TOPICS = ("scan", "pose", "goal", "state", "cmd_vel", "experience", "diagnostics")
WORLD_TOPICS = ("clock", "events", "scene")


def robot_name(index: int) -> str:
    return f"robot{int(index)}"


def robot_index(name: str) -> int:
    """Index of `robotK`; raises DecodeError("unknown_robot") for anything else."""
    if not name.startswith("robot") or not name[5:].isdigit() or (len(name) > 6 and name[5] == "0"):
        raise DecodeError("unknown_robot", f"{name!r} is not a robot id (robot0, robot1, ...)")
    return int(name[5:])


def _check_name(kind: str, name: str) -> str:
    if not name or any(c in name for c in "/*$?#"):
        raise ValueError(f"{kind} name {name!r} must be non-empty without / * $ ? #")
    return name


def robot_key(world: str, robot: str, topic: str) -> str:
    if topic not in ROBOT_TOPICS and topic != "alive":
        raise ValueError(f"unknown robot topic {topic!r}")
    return f"hnrn/{_check_name('world', world)}/{_check_name('robot', robot)}/{topic}"


def world_key(world: str, topic: str) -> str:
    if topic not in WORLD_TOPICS:
        raise ValueError(f"unknown world topic {topic!r}")
    return f"hnrn/{_check_name('world', world)}/{topic}"


def actor_key(world: str) -> str:
    return f"hnrn/{_check_name('world', world)}/learner/actor"


def alive_key(world: str, who: str) -> str:
    """Liveliness token key: `who` is a robot id (agents) or `recorder` / `learner`."""
    return f"hnrn/{_check_name('world', world)}/{_check_name('role', who)}/alive"


def parse_key(key: str) -> tuple[str, str | None, str]:
    """`hnrn/w/robot3/scan` -> ("w", "robot3", "scan"); `hnrn/w/clock` -> ("w", None, "clock")."""
    parts = str(key).split("/")
    if len(parts) == 3 and parts[0] == "hnrn":
        return parts[1], None, parts[2]
    if len(parts) == 4 and parts[0] == "hnrn":
        return parts[1], parts[2], parts[3]
    raise DecodeError("wrong_key", f"{key!r} is not an hnrn key")


# --------------------------------------------------------------------------------------------
# Our own schemas, declared as a protobuf descriptor (the recorder stores it in the MCAP file).

_D = descriptor_pb2.FieldDescriptorProto
_OWN = {
    "RobotState": [
        ("stamp_ns", _D.TYPE_UINT64), ("step", _D.TYPE_UINT32), ("episode", _D.TYPE_UINT32),
        ("robot", _D.TYPE_STRING), ("x", _D.TYPE_DOUBLE), ("y", _D.TYPE_DOUBLE), ("yaw", _D.TYPE_DOUBLE),
        ("v_mps", _D.TYPE_DOUBLE), ("w_rps", _D.TYPE_DOUBLE), ("goal_x", _D.TYPE_DOUBLE),
        ("goal_y", _D.TYPE_DOUBLE), ("radius_m", _D.TYPE_DOUBLE), ("status", _D.TYPE_UINT32),
        ("range_max_m", _D.TYPE_DOUBLE), ("final", _D.TYPE_BOOL), ("seed", _D.TYPE_UINT64),
        ("schema_version", _D.TYPE_UINT32), ("applied_v_mps", _D.TYPE_DOUBLE), ("applied_w_rps", _D.TYPE_DOUBLE),
        ("ranges", _D.TYPE_DOUBLE, "repeated"),
    ],
    "CmdVel": [
        ("stamp_ns", _D.TYPE_UINT64), ("step", _D.TYPE_UINT32), ("episode", _D.TYPE_UINT32),
        ("robot", _D.TYPE_STRING), ("v_mps", _D.TYPE_DOUBLE), ("w_rps", _D.TYPE_DOUBLE),
        ("weight_version", _D.TYPE_UINT64), ("compute_us", _D.TYPE_UINT32), ("schema_version", _D.TYPE_UINT32),
    ],
    "Clock": [
        ("stamp_ns", _D.TYPE_UINT64), ("step", _D.TYPE_UINT32), ("episode", _D.TYPE_UINT32),
        ("mode", _D.TYPE_STRING), ("n_robots", _D.TYPE_UINT32), ("live_robots", _D.TYPE_UINT32),
        ("done", _D.TYPE_BOOL), ("wall_ns", _D.TYPE_UINT64), ("schema_version", _D.TYPE_UINT32),
    ],
    "Event": [
        ("stamp_ns", _D.TYPE_UINT64), ("step", _D.TYPE_UINT32), ("episode", _D.TYPE_UINT32),
        ("kind", _D.TYPE_STRING), ("robot", _D.TYPE_STRING), ("detail_json", _D.TYPE_STRING),
        ("schema_version", _D.TYPE_UINT32),
    ],
    "Experience": [
        ("stamp_ns", _D.TYPE_UINT64), ("step", _D.TYPE_UINT32), ("episode", _D.TYPE_UINT32),
        ("robot", _D.TYPE_STRING), ("world", _D.TYPE_STRING), ("weight_version", _D.TYPE_UINT64),
        ("rows", _D.TYPE_UINT32), ("obs_dim", _D.TYPE_UINT32), ("action_dim", _D.TYPE_UINT32),
        ("obs", _D.TYPE_BYTES), ("action", _D.TYPE_BYTES), ("reward", _D.TYPE_BYTES),
        ("next_obs", _D.TYPE_BYTES), ("terminated", _D.TYPE_BYTES), ("truncated", _D.TYPE_BYTES),
        ("schema_version", _D.TYPE_UINT32),
    ],
    "Diagnostics": [
        ("stamp_ns", _D.TYPE_UINT64), ("wall_ns", _D.TYPE_UINT64), ("robot", _D.TYPE_STRING),
        ("service", _D.TYPE_STRING), ("accepted", _D.TYPE_UINT64), ("rejected_total", _D.TYPE_UINT64),
        ("rejected_json", _D.TYPE_STRING), ("weight_version", _D.TYPE_UINT64), ("steps_answered", _D.TYPE_UINT64),
        ("schema_version", _D.TYPE_UINT32),
    ],
    "Tensor": [
        ("name", _D.TYPE_STRING), ("shape", _D.TYPE_UINT32, "repeated"), ("dtype", _D.TYPE_STRING),
        ("data", _D.TYPE_BYTES),
    ],
    "ActorWeights": [
        ("stamp_ns", _D.TYPE_UINT64), ("version", _D.TYPE_UINT64), ("sha256", _D.TYPE_STRING),
        ("updates", _D.TYPE_UINT64), ("tensors", ".hnrn.v1.Tensor", "repeated"), ("learner", _D.TYPE_STRING),
        ("schema_version", _D.TYPE_UINT32),
    ],
}
"""Arrays in Experience are little-endian float32 (rows x dim), flags uint8 (rows)."""


def _build_own() -> dict[str, type]:
    fdp = descriptor_pb2.FileDescriptorProto(name="hnrn/v1/messages.proto", package="hnrn.v1", syntax="proto3")
    for msg_name, fields in _OWN.items():
        mp = fdp.message_type.add(name=msg_name)
        for number, spec in enumerate(fields, start=1):
            fname, ftype = spec[0], spec[1]
            repeated = len(spec) > 2
            f = mp.field.add(name=fname, number=number,
                             label=_D.LABEL_REPEATED if repeated else _D.LABEL_OPTIONAL)
            if isinstance(ftype, str):
                f.type = _D.TYPE_MESSAGE
                f.type_name = ftype
            else:
                f.type = ftype
    pool = descriptor_pool.Default()
    try:
        fd = pool.FindFileByName(fdp.name)
    except KeyError:
        fd = pool.Add(fdp) and pool.FindFileByName(fdp.name)
    return {name: message_factory.GetMessageClass(fd.message_types_by_name[name]) for name in _OWN}


_CLASSES = _build_own()
RobotStatePb = _CLASSES["RobotState"]
CmdVelPb = _CLASSES["CmdVel"]
ClockPb = _CLASSES["Clock"]
EventPb = _CLASSES["Event"]
ExperiencePb = _CLASSES["Experience"]
ActorWeightsPb = _CLASSES["ActorWeights"]
DiagnosticsPb = _CLASSES["Diagnostics"]


def file_descriptor_set(message_class) -> bytes:
    """The protobuf schema blob MCAP stores for a channel (message file + its dependencies)."""
    fds = descriptor_pb2.FileDescriptorSet()
    seen: set[str] = set()

    def add(fd):
        for dep in fd.dependencies:
            if dep.name not in seen:
                seen.add(dep.name)
                add(dep)
        fd.CopyToProto(fds.file.add())

    add(message_class.DESCRIPTOR.file)
    return fds.SerializeToString()


@dataclass(frozen=True)
class MessageType:
    topic: str
    pb_class: type
    zenoh_encoding: str

    @property
    def schema_name(self) -> str:
        return self.pb_class.DESCRIPTOR.full_name

    @property
    def schema_data(self) -> bytes:
        return file_descriptor_set(self.pb_class)


MESSAGE_TYPES: dict[str, MessageType] = {
    t: MessageType(t, cls, f"application/protobuf;{cls.DESCRIPTOR.full_name}")
    for t, cls in (("scan", LaserScan), ("pose", PoseInFrame), ("goal", PoseInFrame), ("state", RobotStatePb),
                   ("cmd_vel", CmdVelPb), ("experience", ExperiencePb), ("clock", ClockPb), ("events", EventPb),
                   ("scene", SceneUpdate), ("actor", ActorWeightsPb), ("diagnostics", DiagnosticsPb))
}


def message_type_for_key(key: str) -> MessageType | None:
    """The one message type a key carries, or None for a key outside the system."""
    try:
        world, robot, topic = parse_key(key)
    except DecodeError:
        return None
    if robot is None:
        return MESSAGE_TYPES.get(topic) if topic in WORLD_TOPICS else None
    if robot == "learner":
        return MESSAGE_TYPES["actor"] if topic == "actor" else None
    return MESSAGE_TYPES.get(topic) if topic in ROBOT_TOPICS else None


# --------------------------------------------------------------------------------------------
# Attachment and time helpers.

_ATTACHMENT = struct.Struct("<QII")


def stamp_ns(tick: int, dt_s: float) -> int:
    """Simulation time of a tick in integer nanoseconds (exact: tick * round(dt * 1e9))."""
    return int(tick) * int(round(dt_s * 1e9))


def encode_attachment(stamp: int, step: int, episode: int) -> bytes:
    return _ATTACHMENT.pack(int(stamp), int(step), int(episode))


def decode_attachment(data: bytes | None) -> tuple[int, int, int] | None:
    """(stamp_ns, step, episode) or None when absent or malformed."""
    if data is None or len(data) != _ATTACHMENT.size:
        return None
    return _ATTACHMENT.unpack(data)


def _parse(cls, payload, key: str):
    data = bytes(payload)
    if len(data) > MAX_PAYLOAD_BYTES:
        raise DecodeError("oversize", f"{len(data)} bytes > {MAX_PAYLOAD_BYTES}", key)
    msg = cls()
    try:
        msg.ParseFromString(data)
    except (_PbDecodeError, RuntimeError, ValueError) as exc:
        raise DecodeError("truncated", f"not a {cls.DESCRIPTOR.full_name}: {exc}", key) from None
    if hasattr(msg, "schema_version") and msg.schema_version != SCHEMA_VERSION:
        raise DecodeError("schema", f"{cls.DESCRIPTOR.full_name} schema_version {msg.schema_version} != {SCHEMA_VERSION}", key)
    return msg


def _finite(name: str, values, key: str, bound: float = MAX_ABS_VALUE) -> None:
    """Arrays: every entry finite and within +-bound (NaN fails both comparisons)."""
    arr = np.asarray(values, dtype=np.float64)
    if arr.size == 0:
        return
    lo, hi = float(arr.min()), float(arr.max())
    if lo >= -bound and hi <= bound:
        return
    if not np.all(np.isfinite(arr)):
        raise DecodeError("nonfinite", f"{name} has NaN or infinite values", key)
    raise DecodeError("range", f"{name} beyond +-{bound:g}", key)


def _finite_scalars(name: str, values, key: str, bound: float = MAX_ABS_VALUE) -> None:
    """The same check for a handful of floats, without numpy (the per-step hot path)."""
    for v in values:
        if not -bound <= v <= bound:
            if not math.isfinite(v):
                raise DecodeError("nonfinite", f"{name} has NaN or infinite values", key)
            raise DecodeError("range", f"{name} beyond +-{bound:g}", key)


_VALID_ROBOT_IDS: set[str] = set()
"""Robot ids `robot_index` accepted already (a service sees the same few every step); bounded."""


def _check_robot(msg_robot: str, expected: str | None, key: str) -> None:
    if not msg_robot:
        raise DecodeError("truncated", "robot id missing", key)
    if msg_robot not in _VALID_ROBOT_IDS:
        try:
            robot_index(msg_robot)
        except DecodeError as exc:
            raise DecodeError(exc.reason, exc.detail, key) from None
        if len(_VALID_ROBOT_IDS) < 4096:
            _VALID_ROBOT_IDS.add(msg_robot)
    if expected is not None and msg_robot != expected:
        raise DecodeError("wrong_key", f"message for {msg_robot!r} on {expected!r}'s key", key)


def _yaw_quaternion(pose_pb, yaw: float) -> None:
    pose_pb.orientation.z = math.sin(yaw / 2.0)
    pose_pb.orientation.w = math.cos(yaw / 2.0)


def _quaternion_yaw(q) -> float:
    return 2.0 * math.atan2(q.z, q.w)


# --------------------------------------------------------------------------------------------
# scan: foxglove.LaserScan in the world frame (pose = robot pose), ranges in metres.

@dataclass(frozen=True)
class Scan:
    stamp_ns: int
    robot: str
    ranges: np.ndarray  # (B,) float64 metres
    pose: tuple[float, float, float]  # x, y, yaw of the laser (quaternion round trip)


def encode_scan(stamp: int, robot: str, ranges: np.ndarray, x: float, y: float, yaw: float) -> bytes:
    msg = LaserScan(frame_id=f"{WORLD_FRAME}", start_angle=0.0, end_angle=2.0 * math.pi)
    msg.timestamp.FromNanoseconds(int(stamp))
    msg.pose.position.x = float(x)
    msg.pose.position.y = float(y)
    _yaw_quaternion(msg.pose, float(yaw))
    msg.ranges.extend(np.asarray(ranges, dtype=np.float64).tolist())
    return msg.SerializeToString()


def decode_scan(payload, key: str = "", n_beams: int | None = None, range_max_m: float | None = None) -> Scan:
    msg = _parse(LaserScan, payload, key)
    ranges = np.array(msg.ranges, dtype=np.float64)
    _check_ranges(ranges, key, n_beams, range_max_m)
    p = msg.pose.position
    _finite_scalars("scan pose", (p.x, p.y), key)
    robot = parse_key(key)[1] if key else ""
    return Scan(msg.timestamp.ToNanoseconds(), robot or "", ranges, (p.x, p.y, _quaternion_yaw(msg.pose.orientation)))


# --------------------------------------------------------------------------------------------
# pose and goal: foxglove.PoseInFrame in the world frame.

def encode_pose(stamp: int, x: float, y: float, yaw: float = 0.0) -> bytes:
    msg = PoseInFrame(frame_id=WORLD_FRAME)
    msg.timestamp.FromNanoseconds(int(stamp))
    msg.pose.position.x = float(x)
    msg.pose.position.y = float(y)
    _yaw_quaternion(msg.pose, float(yaw))
    return msg.SerializeToString()


def decode_pose(payload, key: str = "") -> tuple[int, float, float, float]:
    """(stamp_ns, x, y, yaw)."""
    msg = _parse(PoseInFrame, payload, key)
    p, q = msg.pose.position, msg.pose.orientation
    _finite_scalars("pose", (p.x, p.y, q.z, q.w), key)
    return msg.timestamp.ToNanoseconds(), p.x, p.y, _quaternion_yaw(q)


# --------------------------------------------------------------------------------------------
# state: everything an agent needs for one step in ONE message (exact float64: the lockstep
# equality needs it), its scan included, so an agent wakes once per step. The same ranges also
# go out as a foxglove.LaserScan on .../scan for Foxglove and recordings.

@dataclass(frozen=True)
class RobotState:
    stamp_ns: int
    step: int
    episode: int
    robot: str
    x: float
    y: float
    yaw: float
    v_mps: float
    w_rps: float
    goal_x: float
    goal_y: float
    radius_m: float
    status: int
    range_max_m: float
    final: bool
    """The episode ended at this step: no command wanted (the observation closes the last transition)."""
    seed: int
    applied_v_mps: float = 0.0
    """The command the world applied on the step that led here (replay --verify re-applies it)."""
    applied_w_rps: float = 0.0
    ranges: np.ndarray | None = None
    """The robot's laser scan (B,) in metres, beam 0 straight ahead, counter-clockwise."""

    @property
    def active(self) -> bool:
        return self.status == STATUS_ACTIVE


_RANGES_FIELD = RobotStatePb.DESCRIPTOR.fields_by_name["ranges"].number
_RANGES_TAG = bytes([(_RANGES_FIELD << 3 | 2) & 0x7F | 0x80, (_RANGES_FIELD << 3 | 2) >> 7])
"""`ranges` is the last field (20) of RobotState, packed: tag, byte length, little-endian doubles.
The scan goes on and off the wire as those raw bytes (numpy, no 360 Python floats each way):
the payload is byte for byte what protobuf writes (a test checks it), and the fast decode below
falls back to the plain parse for anything else."""
assert _RANGES_FIELD < 32 and _RANGES_FIELD == max(f.number for f in RobotStatePb.DESCRIPTOR.fields)


def _varint(n: int) -> bytes:
    out = bytearray()
    while True:
        b, n = n & 0x7F, n >> 7
        out.append(b | 0x80 if n else b)
        if not n:
            return bytes(out)


def encode_state(s: RobotState) -> bytes:
    return encode_state_values(s.stamp_ns, s.step, s.episode, s.robot, s.x, s.y, s.yaw, s.v_mps, s.w_rps, s.goal_x,
                               s.goal_y, s.radius_m, s.status, s.range_max_m, s.final, s.seed, s.applied_v_mps,
                               s.applied_w_rps, s.ranges)


def encode_state_values(stamp_ns: int, step: int, episode: int, robot: str, x: float, y: float, yaw: float,
                        v_mps: float, w_rps: float, goal_x: float, goal_y: float, radius_m: float, status: int,
                        range_max_m: float, final: bool, seed: int, applied_v_mps: float, applied_w_rps: float,
                        ranges: np.ndarray | None) -> bytes:
    """`encode_state` from the field values, without a RobotState first (the world encodes one
    per robot per step, inside the window its agents wait in)."""
    head = RobotStatePb(
        stamp_ns=stamp_ns, step=step, episode=episode, robot=robot, x=x, y=y, yaw=yaw, v_mps=v_mps, w_rps=w_rps,
        goal_x=goal_x, goal_y=goal_y, radius_m=radius_m, status=status, range_max_m=range_max_m, final=final,
        seed=seed, schema_version=SCHEMA_VERSION, applied_v_mps=applied_v_mps, applied_w_rps=applied_w_rps,
    ).SerializeToString()
    if ranges is None:
        return head
    raw = np.ascontiguousarray(ranges, dtype="<f8").tobytes()
    if not raw:
        return head
    return head + _ranges_tail(len(raw) // 8) + raw


_LITTLE_ENDIAN = np.dtype(np.float64) == np.dtype("<f8")
_STATE_TAILS: dict[int, bytes] = {}
"""n_beams -> the bytes that precede that many packed ranges (tag + length), made once."""


def _ranges_tail(n_beams: int) -> bytes:
    tail = _STATE_TAILS.get(n_beams)
    if tail is None:
        tail = _STATE_TAILS.setdefault(n_beams, _RANGES_TAG + _varint(8 * n_beams))
    return tail


_STATE_HEAD = tuple(f for f in RobotStatePb.DESCRIPTOR.fields if f.number != _RANGES_FIELD)
"""RobotState's fields but the ranges, in number order: what `_parse_state` returns the values of."""
_SCHEMA_SLOT = [f.name for f in _STATE_HEAD].index("schema_version")
_DOUBLE = struct.Struct("<d")
_KIND_DOUBLE, _KIND_STRING, _KIND_BOOL = "double", "string", "bool"
_VARINT_LIMITS = {_D.TYPE_UINT32: 2 ** 32, _D.TYPE_UINT64: 2 ** 64}


def _head_tags() -> dict[int, tuple[int, object]]:
    """tag (field number << 3 | wire type) -> (slot in `_STATE_HEAD`, kind): a double, a string,
    a bool, or the bound an unsigned varint must stay under."""
    tags = {}
    for slot, f in enumerate(_STATE_HEAD):
        if f.type == _D.TYPE_DOUBLE:
            tags[f.number << 3 | 1] = (slot, _KIND_DOUBLE)
        elif f.type == _D.TYPE_STRING:
            tags[f.number << 3 | 2] = (slot, _KIND_STRING)
        elif f.type == _D.TYPE_BOOL:
            tags[f.number << 3] = (slot, _KIND_BOOL)
        else:
            tags[f.number << 3] = (slot, _VARINT_LIMITS[f.type])  # KeyError: a new field type needs a kind here
    assert max(tags) < 1 << 14  # every tag fits in two bytes (the loop below reads no more)
    return tags


_HEAD_TAGS = _head_tags()
_HEAD_DEFAULTS = tuple(0.0 if f.type == _D.TYPE_DOUBLE else "" if f.type == _D.TYPE_STRING
                       else False if f.type == _D.TYPE_BOOL else 0 for f in _STATE_HEAD)


def _state_head_values(data: bytes, end: int) -> list | None:
    """The values of `data[:end]`, a RobotState without ranges, as protobuf would parse them,
    or None for anything this reader does not take: then protobuf parses it (with its errors).

    What it takes is what `encode_state` writes: our fields with their own wire types (each
    omitted when zero, the last of a repeated one wins), unsigned varints within their type's
    range, bools 0 or 1, UTF-8 strings, and the current schema version. Why by hand: an agent
    decodes one state per step on cold caches, where each protobuf call and field read costs
    ~15-25 us (the whole state parse, one process after a 100 ms gap: 193 us with protobuf's head,
    150 us with this). tests/services/test_state_decoding.py compares it with protobuf on random
    and corrupted payloads."""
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


def _head_of(m) -> list:
    """A parsed RobotState's values in `_STATE_HEAD` order (what `_state_head_values` returns)."""
    return [getattr(m, f.name) for f in _STATE_HEAD]


def _parse_state(data: bytes, key: str, n_beams: int | None) -> tuple[list, np.ndarray | None]:
    """(the head's values in `_STATE_HEAD` order, ranges or None). With `n_beams` known and the
    payload ending in exactly that many packed ranges, the head goes through
    `_state_head_values` (protobuf where that declines) and the ranges are one copy viewed as
    float64; anything else (another layout, ranges in the head too) takes the plain parse."""
    if n_beams is not None and n_beams > 0 and len(data) <= MAX_PAYLOAD_BYTES:
        size = 8 * n_beams
        tail = _ranges_tail(n_beams)
        start = len(data) - size - len(tail)
        if start >= 0 and data.startswith(tail, start):
            values = _state_head_values(data, start)
            if values is None:
                try:
                    m = _parse(RobotStatePb, data[:start], key)
                except DecodeError:
                    m = None
                if m is not None and not len(m.ranges):
                    values = _head_of(m)
            if values is not None:
                # one copy into a writable buffer, viewed as float64 (not a read-only view + astype)
                raw = bytearray(memoryview(data)[start + len(tail):])
                return values, np.frombuffer(raw, dtype=np.float64) if _LITTLE_ENDIAN else np.frombuffer(raw, "<f8").astype(np.float64)
    m = _parse(RobotStatePb, data, key)
    ranges = np.array(m.ranges, dtype=np.float64) if len(m.ranges) or n_beams is not None else None
    return _head_of(m), ranges


def _check_ranges(ranges: np.ndarray, key: str, n_beams: int | None, range_max_m: float | None) -> None:
    n = ranges.size
    if n_beams is not None and n != n_beams:
        raise DecodeError("size", f"scan has {n} beams, expected {n_beams}", key)
    if n == 0:
        raise DecodeError("size", "scan has no beams", key)
    top = MAX_ABS_VALUE if range_max_m is None else range_max_m + 1e-9
    # the ufuncs' reduce is what .min()/.max() call, without numpy's Python wrappers (hot path)
    if not (np.minimum.reduce(ranges) >= 0.0 and np.maximum.reduce(ranges) <= top):
        if not np.all(np.isfinite(ranges)):
            raise DecodeError("nonfinite", "scan ranges have NaN or infinite values", key)
        raise DecodeError("range", f"scan ranges outside [0, {top:g}] m", key)


def decode_state(payload, key: str = "", robot: str | None = None, n_beams: int | None = None) -> RobotState:
    """`n_beams` given: the state must carry a scan of that many beams (what an agent needs)."""
    (stamp, step, episode, name, x, y, yaw, v, w, goal_x, goal_y, radius, status, range_max, final, seed, _schema,
     applied_v, applied_w), ranges = _parse_state(bytes(payload), key, n_beams)
    _check_robot(name, robot, key)
    _finite_scalars("state", (x, y, yaw, v, w, goal_x, goal_y, radius, range_max, applied_v, applied_w), key)
    if status >= len(STATUS_NAMES):
        raise DecodeError("range", f"status {status}", key)
    if not (radius > 0 and range_max > 0):
        raise DecodeError("range", "radius and range_max must be positive", key)
    if ranges is not None:
        _check_ranges(ranges, key, n_beams, range_max)
    return RobotState(stamp, step, episode, name, x, y, yaw, v, w, goal_x, goal_y, radius, status, range_max,
                      final, seed, applied_v, applied_w, ranges)


# --------------------------------------------------------------------------------------------
# cmd_vel: the agent's answer for (episode, step).

@dataclass(frozen=True)
class CmdVel:
    stamp_ns: int
    step: int
    episode: int
    robot: str
    v_mps: float
    w_rps: float
    weight_version: int = 0
    compute_us: int = 0


CMD_BOUND = 100.0
"""|v|, |w| above this are rejected as garbage (the world clips sane values to its limits)."""


def encode_cmd_vel(c: CmdVel) -> bytes:
    return encode_cmd_vel_values(c.stamp_ns, c.step, c.episode, c.robot, c.v_mps, c.w_rps, c.weight_version,
                                 c.compute_us)


_U32, _U64 = 2 ** 32, 2 ** 64
_PACK_VW = struct.Struct("<Bd")
_ZERO_DOUBLE = bytes(8)
_CMD_ROBOT: dict[str, bytes] = {}
"""robot id -> its CmdVel field 4 as protobuf writes it (tag, length, UTF-8), made once; bounded."""
_CMD_TAIL = CmdVelPb(schema_version=SCHEMA_VERSION).SerializeToString()  # field 9, the last


def encode_cmd_vel_values(stamp_ns: int, step: int, episode: int, robot: str, v_mps: float, w_rps: float,
                          weight_version: int = 0, compute_us: int = 0) -> bytes:
    """`encode_cmd_vel` from the values, byte for byte what protobuf writes: the fields in number
    order, each omitted when zero (proto3; a double when all its bits are zero, so -0.0 is
    written), varints for the integers, little-endian doubles.

    Why by hand: an agent encodes one command per step on cold caches, where building the upb
    message and serializing it costs ~40 us more than joining a few bytes
    (tests/services/test_cmd_vel_encoding.py compares with protobuf). Anything unusual (a
    non-int or out-of-range integer, a non-float speed) goes through protobuf, with its errors."""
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
    out = [b"\x08" + _varint(stamp_ns) if stamp_ns else b"", b"\x10" + _varint(step) if step else b"",
           b"\x18" + _varint(episode) if episode else b"", rb]
    v = _PACK_VW.pack(0x29, v_mps)
    if v[1:] != _ZERO_DOUBLE:
        out.append(v)
    w = _PACK_VW.pack(0x31, w_rps)
    if w[1:] != _ZERO_DOUBLE:
        out.append(w)
    if weight_version:
        out.append(b"\x38" + _varint(weight_version))
    if compute_us:
        out.append(b"\x40" + _varint(compute_us))
    out.append(_CMD_TAIL)
    return b"".join(out)


def decode_cmd_vel(payload, key: str = "", robot: str | None = None) -> CmdVel:
    m = _parse(CmdVelPb, payload, key)
    _check_robot(m.robot, robot, key)
    _finite_scalars("cmd_vel", (m.v_mps, m.w_rps), key, bound=CMD_BOUND)
    return CmdVel(m.stamp_ns, m.step, m.episode, m.robot, m.v_mps, m.w_rps, m.weight_version, m.compute_us)


# --------------------------------------------------------------------------------------------
# clock and events (world level).

@dataclass(frozen=True)
class Clock:
    stamp_ns: int
    step: int
    episode: int
    mode: str
    n_robots: int
    live_robots: int
    done: bool
    wall_ns: int


def encode_clock(c: Clock) -> bytes:
    return ClockPb(stamp_ns=c.stamp_ns, step=c.step, episode=c.episode, mode=c.mode, n_robots=c.n_robots,
                   live_robots=c.live_robots, done=c.done, wall_ns=c.wall_ns, schema_version=SCHEMA_VERSION).SerializeToString()


CLOCK_MODES = ("lockstep", "realtime")


def decode_clock(payload, key: str = "") -> Clock:
    m = _parse(ClockPb, payload, key)
    if m.mode not in CLOCK_MODES:
        raise DecodeError("schema", f"clock mode {m.mode!r} is not one of {', '.join(CLOCK_MODES)}", key)
    if m.live_robots > m.n_robots:
        raise DecodeError("range", f"clock says {m.live_robots} of {m.n_robots} robots live", key)
    return Clock(m.stamp_ns, m.step, m.episode, m.mode, m.n_robots, m.live_robots, m.done, m.wall_ns)


EVENT_KINDS = ("episode_start", "episode_end", "arrived", "collided", "lost", "joined", "deadline_miss", "rejected", "metrics",
               "process_died", "restarted", "gave_up")
"""The world's kinds, then the supervisor's (`deploy.supervisor`: a process died, was restarted, was given up)."""


@dataclass(frozen=True)
class Event:
    stamp_ns: int
    step: int
    episode: int
    kind: str
    robot: str = ""
    detail: dict = field(default_factory=dict)


def encode_event(e: Event) -> bytes:
    return EventPb(stamp_ns=e.stamp_ns, step=e.step, episode=e.episode, kind=e.kind, robot=e.robot,
                   detail_json=json.dumps(e.detail, sort_keys=True, allow_nan=True),
                   schema_version=SCHEMA_VERSION).SerializeToString()


def decode_event(payload, key: str = "") -> Event:
    m = _parse(EventPb, payload, key)
    if m.kind not in EVENT_KINDS:
        raise DecodeError("schema", f"unknown event kind {m.kind!r}", key)
    if m.robot:
        _check_robot(m.robot, None, key)
    try:
        detail = json.loads(m.detail_json) if m.detail_json else {}
    except (json.JSONDecodeError, RecursionError) as exc:
        raise DecodeError("truncated", f"event detail is not JSON: {exc}", key) from None
    if not isinstance(detail, dict):
        raise DecodeError("schema", f"event detail must be a JSON object, got {type(detail).__name__}", key)
    for name, kind in _EVENT_DETAIL.get(m.kind, ()):
        if name in detail and not isinstance(detail[name], kind):
            raise DecodeError("schema", f"{m.kind} event detail {name!r} must be a {kind.__name__}, "
                                        f"got {type(detail[name]).__name__}", key)
    return Event(m.stamp_ns, m.step, m.episode, m.kind, m.robot, detail)


_EVENT_DETAIL = {
    "episode_start": (("scenario", str), ("seed", int)),
    "episode_end": (("metrics", dict),),
    "collided": (("hit", list),),
    "rejected": (("rejected", dict),),
}
"""Fields of an event's detail that its readers use, with their JSON types (others pass as they are)."""


# --------------------------------------------------------------------------------------------
# diagnostics: an agent's report of the input it rejected, counted per kind (the kinds of
# `services.input_guard`), published when the counts change (at most once a second).

@dataclass(frozen=True)
class Diagnostics:
    stamp_ns: int
    """Simulation time of the last observation the agent saw (0 before the first)."""
    robot: str
    service: str
    accepted: int
    rejected: dict
    """kind -> count since the agent started."""
    weight_version: int = 0
    steps_answered: int = 0
    wall_ns: int = 0

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())


def encode_diagnostics(d: Diagnostics) -> bytes:
    return DiagnosticsPb(stamp_ns=d.stamp_ns, wall_ns=d.wall_ns, robot=d.robot, service=d.service, accepted=d.accepted,
                         rejected_total=d.rejected_total, rejected_json=json.dumps(d.rejected, sort_keys=True),
                         weight_version=d.weight_version, steps_answered=d.steps_answered,
                         schema_version=SCHEMA_VERSION).SerializeToString()


def decode_diagnostics(payload, key: str = "") -> Diagnostics:
    m = _parse(DiagnosticsPb, payload, key)
    _check_robot(m.robot, parse_key(key)[1] if key else None, key)
    try:
        rejected = json.loads(m.rejected_json) if m.rejected_json else {}
    except json.JSONDecodeError as exc:
        raise DecodeError("truncated", f"diagnostics counts are not JSON: {exc}", key) from None
    if not isinstance(rejected, dict) or not all(isinstance(k, str) and isinstance(v, int) and v >= 0
                                                 for k, v in rejected.items()):
        raise DecodeError("schema", "diagnostics counts must map kinds to non-negative integers", key)
    if sum(rejected.values()) != m.rejected_total:
        raise DecodeError("range", f"diagnostics total {m.rejected_total} != sum of counts {sum(rejected.values())}", key)
    return Diagnostics(m.stamp_ns, m.robot, m.service, m.accepted, rejected, m.weight_version, m.steps_answered, m.wall_ns)


# --------------------------------------------------------------------------------------------
# experience: a batch of transitions (CONTRACT: actor_input obs, action, reward, next obs,
# terminated, truncated), float32 rows.

@dataclass(frozen=True)
class Experience:
    stamp_ns: int
    step: int
    episode: int
    robot: str
    world: str
    weight_version: int
    obs: np.ndarray  # (R, D) float32
    action: np.ndarray  # (R, A)
    reward: np.ndarray  # (R,)
    next_obs: np.ndarray  # (R, D)
    terminated: np.ndarray  # (R,) bool
    truncated: np.ndarray  # (R,) bool

    @property
    def rows(self) -> int:
        return int(self.obs.shape[0])


def encode_experience(e: Experience) -> bytes:
    obs = np.ascontiguousarray(e.obs, dtype="<f4")
    rows, dim = obs.shape
    act = np.ascontiguousarray(e.action, dtype="<f4").reshape(rows, -1)
    return ExperiencePb(
        stamp_ns=e.stamp_ns, step=e.step, episode=e.episode, robot=e.robot, world=e.world,
        weight_version=e.weight_version, rows=rows, obs_dim=dim, action_dim=act.shape[1],
        obs=obs.tobytes(), action=act.tobytes(), reward=np.ascontiguousarray(e.reward, dtype="<f4").tobytes(),
        next_obs=np.ascontiguousarray(e.next_obs, dtype="<f4").reshape(rows, dim).tobytes(),
        terminated=np.asarray(e.terminated, dtype=np.uint8).tobytes(),
        truncated=np.asarray(e.truncated, dtype=np.uint8).tobytes(), schema_version=SCHEMA_VERSION,
    ).SerializeToString()


def decode_experience(payload, key: str = "", obs_dim: int | None = None) -> Experience:
    m = _parse(ExperiencePb, payload, key)
    _check_robot(m.robot, parse_key(key)[1] if key else None, key)
    if key and m.world and m.world != parse_key(key)[0]:
        raise DecodeError("wrong_key", f"experience of world {m.world!r} on {parse_key(key)[0]!r}'s key", key)
    r, d, a = m.rows, m.obs_dim, m.action_dim
    if r == 0 or d == 0 or a == 0:
        raise DecodeError("size", f"experience rows={r} obs_dim={d} action_dim={a}", key)
    if obs_dim is not None and d != obs_dim:
        raise DecodeError("size", f"experience obs_dim {d}, learner expects {obs_dim}", key)
    sizes = {"obs": 4 * r * d, "next_obs": 4 * r * d, "action": 4 * r * a, "reward": 4 * r, "terminated": r, "truncated": r}
    for name, size in sizes.items():
        if len(getattr(m, name)) != size:
            raise DecodeError("size", f"experience {name} has {len(getattr(m, name))} bytes, expected {size}", key)
    obs = np.frombuffer(m.obs, "<f4").reshape(r, d)
    nxt = np.frombuffer(m.next_obs, "<f4").reshape(r, d)
    act = np.frombuffer(m.action, "<f4").reshape(r, a)
    rew = np.frombuffer(m.reward, "<f4")
    for name, arr in (("obs", obs), ("next_obs", nxt), ("action", act), ("reward", rew)):
        _finite(f"experience {name}", arr, key)
    if np.any(np.abs(act) > 1.0 + 1e-6):
        raise DecodeError("range", "experience actions outside [-1, 1]", key)
    return Experience(m.stamp_ns, m.step, m.episode, m.robot, m.world, m.weight_version, obs, act, rew, nxt,
                      np.frombuffer(m.terminated, np.uint8).astype(bool), np.frombuffer(m.truncated, np.uint8).astype(bool))


# --------------------------------------------------------------------------------------------
# actor weights: versioned, with the canonical sha256 of `services.weights_verify`, which an
# agent checks (with the version and the layout) before swapping them in.

@dataclass(frozen=True)
class ActorWeights:
    version: int
    sha256: str
    updates: int
    params: dict  # name -> np.ndarray float32
    learner: str = ""
    stamp_ns: int = 0


def encode_actor(version: int, params: dict, updates: int = 0, learner: str = "", stamp: int = 0) -> bytes:
    msg = ActorWeightsPb(stamp_ns=stamp, version=version, sha256=params_sha256(params), updates=updates,
                         learner=learner, schema_version=SCHEMA_VERSION)
    for name in sorted(params):
        arr = np.ascontiguousarray(params[name], dtype="<f4")
        msg.tensors.add(name=name, shape=list(arr.shape), dtype="float32", data=arr.tobytes())
    return msg.SerializeToString()


def decode_actor(payload, key: str = "") -> ActorWeights:
    m = _parse(ActorWeightsPb, payload, key)
    if m.sha256 and (len(m.sha256) != 64 or any(c not in "0123456789abcdef" for c in m.sha256)):
        raise DecodeError("schema", "actor sha256 is not 64 lowercase hex digits", key)
    params = {}
    for t in m.tensors:
        if not t.name or t.name in params:
            raise DecodeError("schema", f"tensor name {t.name!r} empty or repeated", key)
        if t.dtype != "float32":
            raise DecodeError("schema", f"tensor {t.name} dtype {t.dtype!r}", key)
        n = int(np.prod(t.shape)) if len(t.shape) else 1
        if len(t.data) != 4 * n:
            raise DecodeError("size", f"tensor {t.name} has {len(t.data)} bytes for shape {list(t.shape)}", key)
        arr = np.frombuffer(t.data, "<f4").reshape(tuple(t.shape))
        _finite(f"tensor {t.name}", arr, key)
        params[t.name] = arr
    if not params:
        raise DecodeError("size", "actor weights without tensors", key)
    return ActorWeights(m.version, m.sha256, m.updates, params, m.learner, m.stamp_ns)


# --------------------------------------------------------------------------------------------
# scene: foxglove.SceneUpdate drawing robots (cylinders + heading arrows), targets and obstacles.

_STATUS_COLORS = {STATUS_ACTIVE: (0.2, 0.5, 0.9, 0.9), STATUS_ARRIVED: (0.2, 0.7, 0.3, 0.9),
                  STATUS_COLLIDED: (0.9, 0.2, 0.2, 0.9), STATUS_LOST: (0.5, 0.5, 0.5, 0.9)}


def encode_scene(stamp: int, poses: np.ndarray, radii: np.ndarray, goals: np.ndarray, status: np.ndarray,
                 circles: np.ndarray, boxes: np.ndarray, arena_half_m: float, static: bool = True) -> bytes:
    """Robots always; targets, obstacles and walls only with `static` (Foxglove keeps entities
    until they are replaced, so the static ones need not be resent every step)."""
    upd = SceneUpdate()

    def entity(eid: str):
        e = upd.entities.add(id=eid, frame_id=WORLD_FRAME)
        e.timestamp.FromNanoseconds(int(stamp))
        return e

    def color(target, rgba):
        target.r, target.g, target.b, target.a = rgba

    robots = entity("robots")
    for i in range(poses.shape[0]):
        x, y, yaw = (float(v) for v in poses[i])
        c = robots.cylinders.add()
        c.pose.position.x, c.pose.position.y, c.pose.position.z = x, y, 0.1
        c.pose.orientation.w = 1.0
        c.size.x = c.size.y = 2.0 * float(radii[i])
        c.size.z = 0.2
        color(c.color, _STATUS_COLORS.get(int(status[i]), _STATUS_COLORS[STATUS_ACTIVE]))
        a = robots.arrows.add(shaft_length=float(radii[i]), shaft_diameter=0.04, head_length=0.08, head_diameter=0.1)
        a.pose.position.x, a.pose.position.y, a.pose.position.z = x, y, 0.22
        _yaw_quaternion(a.pose, yaw)
        color(a.color, (1.0, 1.0, 1.0, 1.0))
        t = robots.texts.add(text=robot_name(i), font_size=0.25, billboard=True)
        t.pose.position.x, t.pose.position.y, t.pose.position.z = x, y, 0.5
        t.pose.orientation.w = 1.0
        color(t.color, (1.0, 1.0, 1.0, 1.0))
    if not static:
        return upd.SerializeToString()
    targets = entity("targets")
    for i in range(goals.shape[0]):
        s = targets.spheres.add()
        s.pose.position.x, s.pose.position.y = float(goals[i, 0]), float(goals[i, 1])
        s.pose.orientation.w = 1.0
        s.size.x = s.size.y = s.size.z = 0.15
        color(s.color, (1.0, 0.8, 0.1, 0.9))
    obstacles = entity("obstacles")
    for cx, cy, r in np.asarray(circles).reshape(-1, 3):
        c = obstacles.cylinders.add()
        c.pose.position.x, c.pose.position.y, c.pose.position.z = float(cx), float(cy), 0.25
        c.pose.orientation.w = 1.0
        c.size.x = c.size.y = 2.0 * float(r)
        c.size.z = 0.5
        color(c.color, (0.4, 0.4, 0.4, 1.0))
    for cx, cy, hw, hh, ang in np.asarray(boxes).reshape(-1, 5):
        b = obstacles.cubes.add()
        b.pose.position.x, b.pose.position.y, b.pose.position.z = float(cx), float(cy), 0.25
        _yaw_quaternion(b.pose, float(ang))
        b.size.x, b.size.y, b.size.z = 2.0 * float(hw), 2.0 * float(hh), 0.5
        color(b.color, (0.4, 0.4, 0.4, 1.0))
    walls = obstacles.lines.add(type=1, thickness=0.05)  # LINE_LOOP
    walls.pose.orientation.w = 1.0
    h = float(arena_half_m)
    for px, py in ((-h, -h), (h, -h), (h, h), (-h, h)):
        walls.points.add(x=px, y=py, z=0.0)
    color(walls.color, (0.8, 0.8, 0.8, 1.0))
    return upd.SerializeToString()


def decode_scene(payload, key: str = "") -> SceneUpdate:
    return _parse(SceneUpdate, payload, key)


DECODERS = {
    "scan": decode_scan, "pose": decode_pose, "goal": decode_pose, "state": decode_state, "cmd_vel": decode_cmd_vel,
    "experience": decode_experience, "clock": decode_clock, "events": decode_event, "scene": decode_scene,
    "actor": decode_actor, "diagnostics": decode_diagnostics,
}


def decode_any(key: str, payload):
    """Decode a payload by its key (used by replay, tests and diagnostics)."""
    mt = message_type_for_key(key)
    if mt is None:
        raise DecodeError("wrong_key", f"{key!r} carries no hnrn message", key)
    return DECODERS[mt.topic](payload, key)
