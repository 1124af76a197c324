"""The fleet bridge's messages as CDR bytes, written directly (rclpy publishes serialized bytes as is).

Why: building the rclpy message objects costs more than the rest of the bridge (measured, one
process, warm: a LaserScan 53 us to build + 18 us to publish, an Odometry 133 + 31 us; as bytes
each is ~5-10 us to write + ~6 us to publish). The layouts are those of `services/ros2_msgs.py`
(the same frames and values); tests/ros2/test_cdr.py checks byte equality with
`rclpy.serialization.serialize_message` of the rclpy messages.

CDR as ROS 2's Fast DDS writes it: the 4-byte encapsulation header (little-endian CDR), then
every field aligned to its own size counted from the end of that header; a string is a uint32
length (with the NUL), its bytes and a NUL; a sequence a uint32 count and its elements.
"""

from __future__ import annotations

import math
import struct

import numpy as np

from services import ros2_msgs as rm

_HEAD = b"\x00\x01\x00\x00"
_ZERO36 = bytes(8 * 36)
_STRINGS: dict[str, bytes] = {}


def _string(text: str) -> bytes:
    """uint32 length + UTF-8 + NUL, cached (frame names repeat every step)."""
    b = _STRINGS.get(text)
    if b is None:
        raw = text.encode() + b"\x00"
        b = struct.pack("<I", len(raw)) + raw
        if len(_STRINGS) < 4096:
            _STRINGS[text] = b
    return b


def _pad(n: int, align: int) -> bytes:
    return bytes(-n % align)


def _header(ns: int, frame: str) -> bytes:
    """CDR body bytes of std_msgs/Header (starts at body offset 0)."""
    return struct.pack("<iI", int(ns) // 1_000_000_000, int(ns) % 1_000_000_000) + _string(frame)


def laser_scan(ns: int, robot: str, ranges: np.ndarray, range_min_m: float, range_max_m: float,
               scan_time_s: float = 0.1) -> bytes:
    r = np.asarray(ranges, dtype="<f4")
    r = np.where(r >= np.float32(range_max_m), np.float32(np.inf), r).astype("<f4")
    n = r.size
    inc = 2.0 * math.pi / n
    body = _header(ns, rm.scan_frame(robot))
    body += _pad(len(body), 4)
    body += struct.pack("<7fI", 0.0, inc * (n - 1), inc, 0.0, scan_time_s, range_min_m, range_max_m, n)
    return b"".join((_HEAD, body, r.tobytes(), b"\x00\x00\x00\x00"))


_ODOM_TAIL = struct.Struct("<7d")
_TWIST = struct.Struct("<6d")


def odometry(ns: int, robot: str, x: float, y: float, yaw: float, v: float, w: float) -> bytes:
    body = _header(ns, rm.odom_frame(robot))
    body += _pad(len(body), 4) + _string(rm.base_frame(robot))
    body += _pad(len(body), 8)
    pose = _ODOM_TAIL.pack(x, y, 0.0, 0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0))
    return b"".join((_HEAD, body, pose, _ZERO36, _TWIST.pack(v, 0.0, 0.0, 0.0, 0.0, w), _ZERO36))


def goal_pose(ns: int, robot: str, x: float, y: float) -> bytes:
    body = _header(ns, rm.odom_frame(robot))
    body += _pad(len(body), 8)
    return b"".join((_HEAD, body, _ODOM_TAIL.pack(x, y, 0.0, 0.0, 0.0, 0.0, 1.0)))


def twist_stamped(ns: int, frame: str, v: float, w: float) -> bytes:
    body = _header(ns, frame)
    body += _pad(len(body), 8)
    return b"".join((_HEAD, body, _TWIST.pack(v, 0.0, 0.0, 0.0, 0.0, w)))


def twist(v: float, w: float) -> bytes:
    return _HEAD + _TWIST.pack(v, 0.0, 0.0, 0.0, 0.0, w)


def clock(ns: int) -> bytes:
    return _HEAD + struct.pack("<iI", int(ns) // 1_000_000_000, int(ns) % 1_000_000_000)
