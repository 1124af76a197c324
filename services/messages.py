"""Every message of the distributed system, under one name for its many importers.

The parts live by concern:
- `services.keys`: the key grammar (hnrn/<world>/<robot>/<topic>, ...) and `DecodeError`;
- `services.schemas`: each message declared once (fields, wire numbers and types), the
  protobuf classes built from them, and which message type each key carries;
- `services.codecs`: encode and decode (with `services.validation`'s checks) and the
  attachment that repeats (stamp_ns, step, episode) beside a payload;
- `services.wire`: the hand-written wire code of the per-step state and command
  (`tools/bench_codec.py` measures why it is kept);
- `services.scene`: the Foxglove scene drawing.
"""

from __future__ import annotations

from services.codecs import (CMD_BOUND, DECODERS, EVENT_DETAIL, WORLD_FRAME, decode_actor, decode_any,
                             decode_attachment, decode_clock, decode_cmd_vel, decode_consumed, decode_diagnostics,
                             decode_event, decode_experience, decode_pose, decode_scan, decode_scene, decode_state,
                             encode_actor, encode_attachment, encode_clock, encode_cmd_vel, encode_cmd_vel_values,
                             encode_consumed, encode_diagnostics, encode_event, encode_experience, encode_pose,
                             encode_scan, encode_state, encode_state_values, stamp_ns)
from services.keys import (ROBOT_TOPICS, WORLD_TOPICS, DecodeError, actor_key, alive_key, consumed_key, parse_key,
                           robot_index, robot_key, robot_name, world_key)
from services.scene import encode_scene
from services.schemas import (CLOCK_MODES, EVENT_KINDS, LEARNER_TOPICS, MESSAGE_TYPES, SCHEMA_VERSION, STATUS_ACTIVE,
                              STATUS_ARRIVED, STATUS_COLLIDED, STATUS_LOST, STATUS_NAMES, ActorWeights, ActorWeightsPb,
                              Clock, ClockPb, CmdVel, CmdVelPb, Consumed, ConsumedPb, Diagnostics, DiagnosticsPb, Event,
                              EventPb, Experience, ExperiencePb, MessageType, RobotState, RobotStatePb, Scan,
                              file_descriptor_set, message_type_for_key)
from services.validation import MAX_ABS_VALUE, MAX_PAYLOAD_BYTES

__all__ = [name for name in dir() if not name.startswith("_") and name != "annotations"]
