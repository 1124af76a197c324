"""Encode and decode every message of `services.schemas`, validating what comes in.

Decoding validates (schema, array sizes, finiteness, ranges, robot id) and raises `DecodeError`
with a short `reason`, so a bad message is rejected and counted, never applied.

The Zenoh attachment repeats (stamp_ns, step, episode) in 16 bytes so the recorder can set the
MCAP publish_time/sequence without decoding payloads.
"""

from __future__ import annotations

import json
import math
import struct
from operator import attrgetter

import numpy as np
from foxglove_schemas_protobuf.LaserScan_pb2 import LaserScan
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

from services import wire
from services.keys import DecodeError, parse_key
from services.schemas import (CLOCK_MODES, EVENT_KINDS, SCHEMA_VERSION, STATUS_NAMES, ActorWeights, ActorWeightsPb,
                              Clock, ClockPb, CmdVel, CmdVelPb, Consumed, ConsumedPb, Diagnostics, DiagnosticsPb,
                              Event, EventPb,
                              Experience, ExperiencePb, RobotState, RobotStatePb, Scan,
                              as_is_fields, message_type_for_key)
from services.validation import (MAX_PAYLOAD_BYTES, check_finite, check_finite_scalars, check_ranges,
                                 check_robot, parse)
from services.weights_verify import params_sha256

WORLD_FRAME = "world"
CMD_BOUND = 100.0
"""|v|, |w| above this are rejected as garbage (the world clips sane values to its limits)."""

# --------------------------------------------------------------------------------------------
# Attachment and time.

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


def set_yaw(pose_pb, yaw: float) -> None:
    pose_pb.orientation.z = math.sin(yaw / 2.0)
    pose_pb.orientation.w = math.cos(yaw / 2.0)


def yaw_of(q) -> float:
    return 2.0 * math.atan2(q.z, q.w)


# --------------------------------------------------------------------------------------------
# scan (foxglove.LaserScan in the world frame, pose = robot pose, ranges in metres) and
# pose / goal (foxglove.PoseInFrame in the world frame).

def encode_scan(stamp: int, robot: str, ranges: np.ndarray, x: float, y: float, yaw: float) -> bytes:
    msg = LaserScan(frame_id=f"{WORLD_FRAME}", start_angle=0.0, end_angle=2.0 * math.pi)
    msg.timestamp.FromNanoseconds(int(stamp))
    msg.pose.position.x = float(x)
    msg.pose.position.y = float(y)
    set_yaw(msg.pose, float(yaw))
    msg.ranges.extend(np.asarray(ranges, dtype=np.float64).tolist())
    return msg.SerializeToString()


def decode_scan(payload, key: str = "", n_beams: int | None = None, range_max_m: float | None = None) -> Scan:
    msg = parse(LaserScan, payload, key)
    ranges = np.array(msg.ranges, dtype=np.float64)
    check_ranges(ranges, key, n_beams, range_max_m)
    p = msg.pose.position
    check_finite_scalars("scan pose", (p.x, p.y), key)
    robot = parse_key(key)[1] if key else ""
    return Scan(msg.timestamp.ToNanoseconds(), robot or "", ranges, (p.x, p.y, yaw_of(msg.pose.orientation)))


def encode_pose(stamp: int, x: float, y: float, yaw: float = 0.0) -> bytes:
    msg = PoseInFrame(frame_id=WORLD_FRAME)
    msg.timestamp.FromNanoseconds(int(stamp))
    msg.pose.position.x = float(x)
    msg.pose.position.y = float(y)
    set_yaw(msg.pose, float(yaw))
    return msg.SerializeToString()


def decode_pose(payload, key: str = "") -> tuple[int, float, float, float]:
    """(stamp_ns, x, y, yaw)."""
    msg = parse(PoseInFrame, payload, key)
    p, q = msg.pose.position, msg.pose.orientation
    check_finite_scalars("pose", (p.x, p.y, q.z, q.w), key)
    return msg.timestamp.ToNanoseconds(), p.x, p.y, yaw_of(q)


# --------------------------------------------------------------------------------------------
# state: the same ranges also go out as a foxglove.LaserScan on .../scan (for Foxglove and
# recordings); the state's own copy is what the agent reads.

_STATE_FIELDS = as_is_fields(RobotState)
"""RobotState's fields but the ranges (which `services.wire` writes as raw bytes), in declaration order."""
_state_values = attrgetter(*_STATE_FIELDS)


def encode_state(s: RobotState) -> bytes:
    return encode_state_values(*[getattr(s, name) for name in _STATE_FIELDS], s.ranges)


def encode_state_values(*values) -> bytes:
    """`encode_state` from RobotState's field values in declaration order, without a RobotState
    first (the world encodes one per robot per step, inside the window its agents wait in)."""
    *head, ranges = values
    pb = RobotStatePb(**dict(zip(_STATE_FIELDS, head)), schema_version=SCHEMA_VERSION)
    return wire.with_ranges(pb.SerializeToString(), ranges)


def _parse_state(data: bytes, key: str, n_beams: int | None) -> tuple:
    """(the parsed message, its ranges or None). With `n_beams` known and the payload ending in
    exactly that many packed ranges, protobuf parses the rest and the ranges are viewed as they
    are (`services.wire`); anything else (another layout, ranges in the rest too) takes the
    plain parse."""
    if n_beams is not None and n_beams > 0 and len(data) <= MAX_PAYLOAD_BYTES:
        start = wire.split_ranges(data, n_beams)
        if start is not None:
            try:
                m = parse(RobotStatePb, data[:start], key)
            except DecodeError:
                m = None  # the plain parse below says why
            if m is not None and not len(m.ranges):
                return m, wire.ranges_view(data, start, n_beams)
    m = parse(RobotStatePb, data, key)
    return m, np.array(m.ranges, dtype=np.float64) if len(m.ranges) or n_beams is not None else None


def decode_state(payload, key: str = "", robot: str | None = None, n_beams: int | None = None) -> RobotState:
    """`n_beams` given: the state must carry a scan of that many beams (what an agent needs)."""
    m, ranges = _parse_state(bytes(payload), key, n_beams)
    s = RobotState(*_state_values(m), ranges)
    check_robot(s.robot, robot, key)
    check_finite_scalars("state", (s.x, s.y, s.yaw, s.v_mps, s.w_rps, s.goal_x, s.goal_y, s.radius_m, s.range_max_m,
                              s.applied_v_mps, s.applied_w_rps), key)
    if s.status >= len(STATUS_NAMES):
        raise DecodeError("range", f"status {s.status}", key)
    if not (s.radius_m > 0 and s.range_max_m > 0):
        raise DecodeError("range", "radius and range_max must be positive", key)
    if ranges is not None:
        check_ranges(ranges, key, n_beams, s.range_max_m)
    return s


# --------------------------------------------------------------------------------------------
# cmd_vel and clock: their fields go on the wire as they are.

_cmd_vel_values = attrgetter(*as_is_fields(CmdVel))
_CLOCK_FIELDS = as_is_fields(Clock)
_clock_values = attrgetter(*_CLOCK_FIELDS)


_U32_MAX = 2 ** 32 - 1


def encode_cmd_vel_values(stamp_ns: int, step: int, episode: int, robot: str, v_mps: float, w_rps: float,
                          weight_version: int = 0, compute_us: int = 0) -> bytes:
    """`encode_cmd_vel` from the values, without a CmdVel first (the agent's per-step answer).
    `compute_us` saturates at the uint32 maximum: a stalled step's figure must not lose the command."""
    return CmdVelPb(stamp_ns=stamp_ns, step=step, episode=episode, robot=robot, v_mps=v_mps, w_rps=w_rps,
                    weight_version=weight_version, compute_us=min(int(compute_us), _U32_MAX),
                    schema_version=SCHEMA_VERSION).SerializeToString()


def encode_cmd_vel(c: CmdVel) -> bytes:
    return encode_cmd_vel_values(*_cmd_vel_values(c))


def decode_cmd_vel(payload, key: str = "", robot: str | None = None) -> CmdVel:
    m = parse(CmdVelPb, payload, key)
    check_robot(m.robot, robot, key)
    check_finite_scalars("cmd_vel", (m.v_mps, m.w_rps), key, bound=CMD_BOUND)
    return CmdVel(*_cmd_vel_values(m))


def encode_clock(c: Clock) -> bytes:
    return ClockPb(**dict(zip(_CLOCK_FIELDS, _clock_values(c))),
                   schema_version=SCHEMA_VERSION).SerializeToString()


def decode_clock(payload, key: str = "") -> Clock:
    m = parse(ClockPb, payload, key)
    if m.mode not in CLOCK_MODES:
        raise DecodeError("schema", f"clock mode {m.mode!r} is not one of {', '.join(CLOCK_MODES)}", key)
    if m.live_robots > m.n_robots:
        raise DecodeError("range", f"clock says {m.live_robots} of {m.n_robots} robots live", key)
    return Clock(*_clock_values(m))


# --------------------------------------------------------------------------------------------
# events, diagnostics, experience and actor weights: the fields that differ on the wire (JSON
# text, array bytes, tensors) are converted here; the others go as they are.

def _as_is(value) -> dict:
    return {name: getattr(value, name) for name in as_is_fields(type(value))}


def _from_pb(cls, m, **converted):
    return cls(**{name: getattr(m, name) for name in as_is_fields(cls)}, **converted)


EVENT_DETAIL = {
    "episode_start": (("scenario", str), ("seed", int)),
    "episode_end": (("metrics", dict),),
    "collided": (("hit", list),),
    "rejected": (("rejected", dict),),
}
"""Fields of an event's detail that its readers use, with their JSON types (others pass as they are)."""


def encode_event(e: Event) -> bytes:
    return EventPb(**_as_is(e), detail_json=json.dumps(e.detail, sort_keys=True, allow_nan=True),
                   schema_version=SCHEMA_VERSION).SerializeToString()


def decode_event(payload, key: str = "") -> Event:
    m = parse(EventPb, payload, key)
    if m.kind not in EVENT_KINDS:
        raise DecodeError("schema", f"unknown event kind {m.kind!r}", key)
    if m.robot:
        check_robot(m.robot, None, key)
    try:
        detail = json.loads(m.detail_json) if m.detail_json else {}
    except (json.JSONDecodeError, RecursionError) as exc:
        raise DecodeError("truncated", f"event detail is not JSON: {exc}", key) from None
    if not isinstance(detail, dict):
        raise DecodeError("schema", f"event detail must be a JSON object, got {type(detail).__name__}", key)
    for name, kind in EVENT_DETAIL.get(m.kind, ()):
        if name in detail and not isinstance(detail[name], kind):
            raise DecodeError("schema", f"{m.kind} event detail {name!r} must be a {kind.__name__}, "
                                        f"got {type(detail[name]).__name__}", key)
    return _from_pb(Event, m, detail=detail)


def encode_diagnostics(d: Diagnostics) -> bytes:
    return DiagnosticsPb(**_as_is(d), rejected_total=d.rejected_total,
                         rejected_json=json.dumps(d.rejected, sort_keys=True),
                         schema_version=SCHEMA_VERSION).SerializeToString()


def decode_diagnostics(payload, key: str = "") -> Diagnostics:
    m = parse(DiagnosticsPb, payload, key)
    check_robot(m.robot, parse_key(key)[1] if key else None, key)
    try:
        rejected = json.loads(m.rejected_json) if m.rejected_json else {}
    except json.JSONDecodeError as exc:
        raise DecodeError("truncated", f"diagnostics counts are not JSON: {exc}", key) from None
    if not isinstance(rejected, dict) or not all(isinstance(k, str) and isinstance(v, int) and v >= 0
                                                 for k, v in rejected.items()):
        raise DecodeError("schema", "diagnostics counts must map kinds to non-negative integers", key)
    if sum(rejected.values()) != m.rejected_total:
        raise DecodeError("range", f"diagnostics total {m.rejected_total} != sum of counts {sum(rejected.values())}", key)
    return _from_pb(Diagnostics, m, rejected=rejected)


_FLOAT_ARRAYS = ("obs", "next_obs", "action", "reward")
_FLAG_ARRAYS = ("terminated", "truncated")


def encode_experience(e: Experience) -> bytes:
    obs = np.ascontiguousarray(e.obs, dtype="<f4")
    rows, dim = obs.shape
    act = np.ascontiguousarray(e.action, dtype="<f4").reshape(rows, -1)
    return ExperiencePb(
        **_as_is(e), rows=rows, obs_dim=dim, action_dim=act.shape[1],
        obs=obs.tobytes(), action=act.tobytes(), reward=np.ascontiguousarray(e.reward, dtype="<f4").tobytes(),
        next_obs=np.ascontiguousarray(e.next_obs, dtype="<f4").reshape(rows, dim).tobytes(),
        terminated=np.asarray(e.terminated, dtype=np.uint8).tobytes(),
        truncated=np.asarray(e.truncated, dtype=np.uint8).tobytes(), schema_version=SCHEMA_VERSION,
    ).SerializeToString()


def decode_experience(payload, key: str = "", obs_dim: int | None = None) -> Experience:
    m = parse(ExperiencePb, payload, key)
    check_robot(m.robot, parse_key(key)[1] if key else None, key)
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
    arrays = {"obs": np.frombuffer(m.obs, "<f4").reshape(r, d), "action": np.frombuffer(m.action, "<f4").reshape(r, a),
              "reward": np.frombuffer(m.reward, "<f4"), "next_obs": np.frombuffer(m.next_obs, "<f4").reshape(r, d)}
    for name in _FLOAT_ARRAYS:
        check_finite(f"experience {name}", arrays[name], key)
    if np.any(np.abs(arrays["action"]) > 1.0 + 1e-6):
        raise DecodeError("range", "experience actions outside [-1, 1]", key)
    flags = {name: np.frombuffer(getattr(m, name), np.uint8).astype(bool) for name in _FLAG_ARRAYS}
    return _from_pb(Experience, m, **arrays, **flags)


def encode_actor(version: int, params: dict, updates: int = 0, learner: str = "", stamp: int = 0) -> bytes:
    msg = ActorWeightsPb(stamp_ns=stamp, version=version, sha256=params_sha256(params), updates=updates,
                         learner=learner, schema_version=SCHEMA_VERSION)
    for name in sorted(params):
        arr = np.ascontiguousarray(params[name], dtype="<f4")
        msg.tensors.add(name=name, shape=list(arr.shape), dtype="float32", data=arr.tobytes())
    return msg.SerializeToString()


def decode_actor(payload, key: str = "") -> ActorWeights:
    m = parse(ActorWeightsPb, payload, key)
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
        check_finite(f"tensor {t.name}", arr, key)
        params[t.name] = arr
    if not params:
        raise DecodeError("size", "actor weights without tensors", key)
    return _from_pb(ActorWeights, m, params=params)


def encode_consumed(c: Consumed) -> bytes:
    return ConsumedPb(**_as_is(c), schema_version=SCHEMA_VERSION).SerializeToString()


def decode_consumed(payload, key: str = "") -> Consumed:
    """The world's own checks (a tick it published, on its time grid) are `services.pacing`'s."""
    m = parse(ConsumedPb, payload, key)
    if not m.world:
        raise DecodeError("truncated", "consumed without its world", key)
    if key and m.world != parse_key(key)[0]:
        raise DecodeError("wrong_key", f"consumed of world {m.world!r} on {parse_key(key)[0]!r}'s key", key)
    if m.step > m.stamp_ns:
        # the step counts ticks of one episode, the stamp ns of all of them: never fewer
        raise DecodeError("range", f"consumed step {m.step} beyond its stamp {m.stamp_ns} ns", key)
    return _from_pb(Consumed, m)


# --------------------------------------------------------------------------------------------
# scene (drawn by services.scene) and dispatch by key.


def decode_scene(payload, key: str = "") -> SceneUpdate:
    return parse(SceneUpdate, payload, key)


DECODERS = {
    "scan": decode_scan, "pose": decode_pose, "goal": decode_pose, "state": decode_state, "cmd_vel": decode_cmd_vel,
    "experience": decode_experience, "clock": decode_clock, "events": decode_event, "scene": decode_scene,
    "actor": decode_actor, "diagnostics": decode_diagnostics, "consumed": decode_consumed,
}


def decode_any(key: str, payload):
    """Decode a payload by its key (used by replay, tests and diagnostics)."""
    mt = message_type_for_key(key)
    if mt is None:
        raise DecodeError("wrong_key", f"{key!r} carries no hnrn message", key)
    return DECODERS[mt.topic](payload, key)
