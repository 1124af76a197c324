"""The fleet bridge's messages as CDR bytes, written directly (rclpy publishes serialized bytes as is),
and the fields the drive bridge reads of a robot's scan and odometry.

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
from typing import NamedTuple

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


# --------------------------------------------------------------------------------------------
# Reading: the fields `hnrn drive` uses of a robot's LaserScan and Odometry, from their CDR.
# Why: rclpy's deserialization builds the whole message object first (a 360-beam LaserScan ~0.2
# ms on cold caches, these ~0.07 ms), on the scan -> cmd_vel path. Any encapsulation but plain
# CDR (XCDR2, ...) returns None: the caller deserializes with rclpy then.

_ENDIAN = {b"\x00\x01": "<", b"\x00\x00": ">"}
_SCAN_FIELDS = {e: struct.Struct(f"{e}7fI") for e in "<>"}
_POSE = {e: struct.Struct(f"{e}7d") for e in "<>"}
_TWIST_READ = {e: struct.Struct(f"{e}6d") for e in "<>"}


def _skip_string(data, e: str, at: int) -> int:
    """Where the field after the CDR string at body offset `at` (4-aligned) starts."""
    (n,) = struct.unpack_from(f"{e}I", data, 4 + at)
    if 4 + at + 4 + n > len(data):
        raise ValueError("CDR string runs past the message")
    return at + 4 + n


class ScanFields(NamedTuple):
    """A tuple: made per scan, and a frozen dataclass's __init__ costs several times more."""

    stamp_ns: int
    angle_min: float
    angle_increment: float
    range_min: float
    range_max: float
    ranges: np.ndarray
    """float32, as on the wire."""


def read_laser_scan(data) -> ScanFields | None:
    """sensor_msgs/LaserScan's fields but intensities; ValueError when truncated."""
    try:
        return _read_laser_scan(data)
    except struct.error as exc:
        raise ValueError(f"LaserScan CDR: {exc}") from None


def _read_laser_scan(data) -> ScanFields | None:
    e = _ENDIAN.get(bytes(data[:2]))
    if e is None:
        return None
    if len(data) < 16:
        raise ValueError("LaserScan CDR too short")
    sec, nsec = struct.unpack_from(f"{e}iI", data, 4)
    at = _skip_string(data, e, 8)
    at += -at % 4
    if 4 + at + 32 > len(data):
        raise ValueError("LaserScan CDR too short")
    angle_min, _, inc, _, _, rmin, rmax, n = _SCAN_FIELDS[e].unpack_from(data, 4 + at)
    start = 4 + at + 32
    if start + 4 * n > len(data):
        raise ValueError(f"LaserScan CDR holds fewer than its {n} ranges")
    ranges = np.frombuffer(data, dtype=f"{e}f4", count=n, offset=start)
    return ScanFields(sec * 1_000_000_000 + nsec, angle_min, inc, rmin, rmax, ranges)


def read_odometry(data) -> tuple[float, float, float, float, float, float, float, float] | None:
    """nav_msgs/Odometry's (x, y, qx, qy, qz, qw, linear x, angular z); ValueError when truncated."""
    try:
        return _read_odometry(data)
    except struct.error as exc:
        raise ValueError(f"Odometry CDR: {exc}") from None


def _read_odometry(data) -> tuple[float, float, float, float, float, float, float, float] | None:
    e = _ENDIAN.get(bytes(data[:2]))
    if e is None:
        return None
    if len(data) < 16:
        raise ValueError("Odometry CDR too short")
    at = _skip_string(data, e, 8)
    at += -at % 4
    at = _skip_string(data, e, at)
    at += -at % 8
    if 4 + at + 8 * (7 + 36 + 6) > len(data):
        raise ValueError("Odometry CDR too short")
    x, y, _, qx, qy, qz, qw = _POSE[e].unpack_from(data, 4 + at)
    vx, _, _, _, _, wz = _TWIST_READ[e].unpack_from(data, 4 + at + 8 * (7 + 36))
    return x, y, qx, qy, qz, qw, vx, wz
