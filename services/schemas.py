"""Every message of the distributed system, each declared once.

Where a Foxglove well-known schema fits it is used as is (LaserScan, PoseInFrame, SceneUpdate),
so Foxglove draws the run. The rest are messages of our own, package `hnrn.v1`, versioned by
their full name: each is a frozen dataclass (the value the codecs return) whose fields carry
their protobuf number and type (`wire`). The protobuf descriptor, the generated message classes
(`RobotStatePb`, ...) and the schema blob the recorder stores in MCAP files are all built from
these declarations at import: no .proto file, no protoc step.

A Python field may differ from its wire form where the wire needs a flat type (a dict goes as
JSON text, arrays as little-endian bytes); `wire(..., name=...)` names the wire field then, and
`own_message(wire_only=...)` declares the fields that exist on the wire only (array sizes, a
total). Every message but Tensor carries `schema_version` (the decoders reject other versions).

Time: every message carries the simulation time `stamp_ns` (= tick * dt, an exact integer).
Each key carries exactly one message type (`message_type_for_key`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from foxglove_schemas_protobuf.LaserScan_pb2 import LaserScan
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap_protobuf.schema import build_file_descriptor_set

from hnrn_core.training.transitions import Transition
from services.keys import ROBOT_TOPICS, WORLD_TOPICS, DecodeError, parse_key

SCHEMA_VERSION = 1

STATUS_ACTIVE, STATUS_ARRIVED, STATUS_COLLIDED, STATUS_LOST = 0, 1, 2, 3
STATUS_NAMES = ("active", "arrived", "collided", "lost")

_F = descriptor_pb2.FieldDescriptorProto
UINT32, UINT64, DOUBLE, BOOL, STRING, BYTES = (_F.TYPE_UINT32, _F.TYPE_UINT64, _F.TYPE_DOUBLE, _F.TYPE_BOOL,
                                               _F.TYPE_STRING, _F.TYPE_BYTES)
PACKAGE = "hnrn.v1"


class WireField(NamedTuple):
    number: int
    kind: int | str
    """A protobuf scalar type, or the name of another of our messages."""
    name: str = ""
    """The wire name when it differs from the Python field's."""
    repeated: bool = False
    converted: bool = False
    """The codec converts the value (JSON text, array bytes, tensors) rather than copying it."""


def wire(number: int, kind: int | str, *, name: str = "", repeated: bool = False, converted: bool = False,
         **dataclass_field):
    """A dataclass field that goes on the wire as protobuf field `number` of type `kind`
    (under another `name`: always a converted value)."""
    w = WireField(number, kind, name, repeated, converted or bool(name))
    return field(metadata={"wire": w}, **dataclass_field)


_DECLARED: dict[str, list[tuple[str, WireField]]] = {}
"""message name -> its wire fields (Python name or "", field), in declaration order."""


def own_message(version_field: int | None = None, wire_only: tuple[WireField, ...] = ()):
    """Register a dataclass as one of our messages: its `wire` fields, then the wire-only ones
    and `schema_version` (at `version_field`)."""
    def register(cls):
        fields = [(f.name, f.metadata["wire"]._replace(name=f.metadata["wire"].name or f.name))
                  for f in dataclasses.fields(cls) if "wire" in f.metadata]
        fields += [("", w) for w in wire_only]
        if version_field is not None:
            fields.append(("", WireField(version_field, UINT32, "schema_version")))
        numbers = [w.number for _, w in fields]
        assert len(set(numbers)) == len(numbers), f"{cls.__name__}: a field number is used twice"
        _DECLARED[cls.__name__] = sorted(fields, key=lambda item: item[1].number)
        return cls
    return register


# --------------------------------------------------------------------------------------------
# The messages.

@own_message(version_field=17)
@dataclass(frozen=True)
class RobotState:
    """Everything an agent needs for one step in ONE message, its scan included, so an agent
    wakes once per step. Exact float64 throughout: lockstep runs compare them bit for bit."""
    stamp_ns: int = wire(1, UINT64)
    step: int = wire(2, UINT32)
    episode: int = wire(3, UINT32)
    robot: str = wire(4, STRING)
    x: float = wire(5, DOUBLE)
    y: float = wire(6, DOUBLE)
    yaw: float = wire(7, DOUBLE)
    v_mps: float = wire(8, DOUBLE)
    w_rps: float = wire(9, DOUBLE)
    goal_x: float = wire(10, DOUBLE)
    goal_y: float = wire(11, DOUBLE)
    radius_m: float = wire(12, DOUBLE)
    status: int = wire(13, UINT32)
    range_max_m: float = wire(14, DOUBLE)
    final: bool = wire(15, BOOL)
    """The episode ended at this step: no command wanted (the observation closes the last transition)."""
    seed: int = wire(16, UINT64)
    applied_v_mps: float = wire(18, DOUBLE, default=0.0)
    """The command the world applied on the step that led here (replay --verify re-applies it)."""
    applied_w_rps: float = wire(19, DOUBLE, default=0.0)
    ranges: np.ndarray | None = wire(20, DOUBLE, repeated=True, converted=True, default=None)
    """The robot's laser scan (B,) in metres, beam 0 straight ahead, counter-clockwise. The last
    field, so that the fast codec of `services.wire` finds it at the end of the payload."""

    @property
    def active(self) -> bool:
        return self.status == STATUS_ACTIVE


@own_message(version_field=9)
@dataclass(frozen=True)
class CmdVel:
    """The agent's answer for (episode, step)."""
    stamp_ns: int = wire(1, UINT64)
    step: int = wire(2, UINT32)
    episode: int = wire(3, UINT32)
    robot: str = wire(4, STRING)
    v_mps: float = wire(5, DOUBLE)
    w_rps: float = wire(6, DOUBLE)
    weight_version: int = wire(7, UINT64, default=0)
    compute_us: int = wire(8, UINT32, default=0)


CLOCK_MODES = ("lockstep", "realtime")


@own_message(version_field=9)
@dataclass(frozen=True)
class Clock:
    """The world's tick: lockstep or realtime, how many robots are live, whether the run is done."""
    stamp_ns: int = wire(1, UINT64)
    step: int = wire(2, UINT32)
    episode: int = wire(3, UINT32)
    mode: str = wire(4, STRING)
    n_robots: int = wire(5, UINT32)
    live_robots: int = wire(6, UINT32)
    done: bool = wire(7, BOOL)
    wall_ns: int = wire(8, UINT64)


EVENT_KINDS = ("episode_start", "episode_end", "arrived", "collided", "lost", "joined", "deadline_miss", "rejected", "metrics",
               "process_died", "restarted", "gave_up")
"""The world's kinds, then the supervisor's (`deploy.supervisor`: a process died, was restarted, was given up)."""


@own_message(version_field=7)
@dataclass(frozen=True)
class Event:
    stamp_ns: int = wire(1, UINT64)
    step: int = wire(2, UINT32)
    episode: int = wire(3, UINT32)
    kind: str = wire(4, STRING)
    robot: str = wire(5, STRING, default="")
    detail: dict = wire(6, STRING, name="detail_json", default_factory=dict)
    """JSON object on the wire; the fields its readers use are typed by `codecs.EVENT_DETAIL`."""


@own_message(version_field=16, wire_only=(WireField(7, UINT32, "rows"), WireField(8, UINT32, "obs_dim"),
                                          WireField(9, UINT32, "action_dim")))
@dataclass(frozen=True)
class Experience:
    """A batch of transitions (actor input, action, reward, next input, terminated, truncated).
    On the wire the arrays are little-endian float32 (rows x dim) and the flags uint8 (rows)."""
    stamp_ns: int = wire(1, UINT64)
    step: int = wire(2, UINT32)
    episode: int = wire(3, UINT32)
    robot: str = wire(4, STRING)
    world: str = wire(5, STRING)
    weight_version: int = wire(6, UINT64)
    obs: np.ndarray = wire(10, BYTES, converted=True)  # (R, D) float32
    action: np.ndarray = wire(11, BYTES, converted=True)  # (R, A)
    reward: np.ndarray = wire(12, BYTES, converted=True)  # (R,)
    next_obs: np.ndarray = wire(13, BYTES, converted=True)  # (R, D)
    terminated: np.ndarray = wire(14, BYTES, converted=True)  # (R,) bool
    truncated: np.ndarray = wire(15, BYTES, converted=True)  # (R,) bool

    @property
    def rows(self) -> int:
        return int(self.obs.shape[0])

    def transition(self) -> Transition:
        """The rows as the learner's replay buffer takes them."""
        return Transition(self.obs, self.action, self.reward, self.next_obs, self.terminated, self.truncated)


@own_message(version_field=10, wire_only=(WireField(6, UINT64, "rejected_total"),))
@dataclass(frozen=True)
class Diagnostics:
    """An agent's report of the input it rejected, counted per kind (the kinds of
    `services.input_guard`), published when the counts change (at most once a second)."""
    stamp_ns: int = wire(1, UINT64)
    """Simulation time of the last observation the agent saw (0 before the first)."""
    robot: str = wire(3, STRING)
    service: str = wire(4, STRING)
    accepted: int = wire(5, UINT64)
    rejected: dict = wire(7, STRING, name="rejected_json")
    """kind -> count since the agent started (JSON on the wire, with its total beside it)."""
    weight_version: int = wire(8, UINT64, default=0)
    steps_answered: int = wire(9, UINT64, default=0)
    wall_ns: int = wire(2, UINT64, default=0)

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())


@own_message()
@dataclass(frozen=True)
class Tensor:
    """One array of ActorWeights: `data` is little-endian, of `dtype` ("float32") and `shape`."""
    name: str = wire(1, STRING)
    shape: tuple = wire(2, UINT32, repeated=True)
    dtype: str = wire(3, STRING)
    data: bytes = wire(4, BYTES)


@own_message(version_field=7)
@dataclass(frozen=True)
class ActorWeights:
    """Versioned actor weights with the canonical sha256 of `services.weights_verify`, which an
    agent checks (with the version and the layout) before swapping them in."""
    version: int = wire(2, UINT64)
    sha256: str = wire(3, STRING)
    updates: int = wire(4, UINT64)
    params: dict = wire(5, "Tensor", name="tensors", repeated=True)  # name -> np.ndarray float32
    learner: str = wire(6, STRING, default="")
    stamp_ns: int = wire(1, UINT64, default=0)


@own_message(version_field=7)
@dataclass(frozen=True)
class Consumed:
    """The learner's progress through one world's experience: the last world step whose rows it
    handed to its trainer (a paced world runs at most a few steps ahead of it, `services.pacing`)."""
    stamp_ns: int = wire(1, UINT64)
    """The simulation time of that step's state (the stamp of its rows)."""
    step: int = wire(2, UINT32)
    episode: int = wire(3, UINT32)
    world: str = wire(4, STRING)
    updates: int = wire(5, UINT64, default=0)
    """The trainer's gradient steps when it took them."""
    rows: int = wire(6, UINT64, default=0)
    """Rows of this world handed to the trainer so far."""


@dataclass(frozen=True)
class Scan:
    """A decoded foxglove.LaserScan (the Foxglove copy of a state's ranges, on .../scan)."""
    stamp_ns: int
    robot: str
    ranges: np.ndarray  # (B,) float64 metres
    pose: tuple[float, float, float]  # x, y, yaw of the laser (quaternion round trip)


# --------------------------------------------------------------------------------------------
# The protobuf classes, built from the declarations above.

def _file_descriptor() -> descriptor_pb2.FileDescriptorProto:
    fdp = descriptor_pb2.FileDescriptorProto(name="hnrn/v1/messages.proto", package=PACKAGE, syntax="proto3")
    for msg_name, fields in _DECLARED.items():
        mp = fdp.message_type.add(name=msg_name)
        for _, w in fields:
            f = mp.field.add(name=w.name, number=w.number, label=_F.LABEL_REPEATED if w.repeated else _F.LABEL_OPTIONAL)
            if isinstance(w.kind, str):
                f.type, f.type_name = _F.TYPE_MESSAGE, f".{PACKAGE}.{w.kind}"
            else:
                f.type = w.kind
    return fdp


def _message_classes() -> dict[str, type]:
    fdp = _file_descriptor()
    pool = descriptor_pool.Default()
    try:
        fd = pool.FindFileByName(fdp.name)
    except KeyError:  # first import in this process
        pool.Add(fdp)
        fd = pool.FindFileByName(fdp.name)
    return {name: message_factory.GetMessageClass(fd.message_types_by_name[name]) for name in _DECLARED}


_CLASSES = _message_classes()
RobotStatePb = _CLASSES["RobotState"]
CmdVelPb = _CLASSES["CmdVel"]
ClockPb = _CLASSES["Clock"]
EventPb = _CLASSES["Event"]
ExperiencePb = _CLASSES["Experience"]
ActorWeightsPb = _CLASSES["ActorWeights"]
DiagnosticsPb = _CLASSES["Diagnostics"]
ConsumedPb = _CLASSES["Consumed"]


def as_is_fields(cls) -> tuple[str, ...]:
    """The fields of `cls` that go on the wire as they are, in declaration order: what a codec
    copies between the dataclass and its protobuf message without converting."""
    return tuple(f.name for f in dataclasses.fields(cls) if "wire" in f.metadata and not f.metadata["wire"].converted)


def file_descriptor_set(message_class) -> bytes:
    """The protobuf schema blob MCAP stores for a channel (message file + its dependencies)."""
    return build_file_descriptor_set(message_class).SerializeToString()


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
                   ("scene", SceneUpdate), ("actor", ActorWeightsPb), ("diagnostics", DiagnosticsPb),
                   ("consumed", ConsumedPb))
}


LEARNER_TOPICS = ("actor", "consumed")
"""The learner's keys, `hnrn/<world>/learner/<topic>`."""


def message_type_for_key(key: str) -> MessageType | None:
    """The one message type a key carries, or None for a key outside the system."""
    try:
        world, robot, topic = parse_key(key)
    except DecodeError:
        return None
    if robot is None:
        return MESSAGE_TYPES.get(topic) if topic in WORLD_TOPICS else None
    if robot == "learner":
        return MESSAGE_TYPES[topic] if topic in LEARNER_TOPICS else None
    return MESSAGE_TYPES.get(topic) if topic in ROBOT_TOPICS else None
