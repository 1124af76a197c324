"""The checks every decoder applies before a payload's values are used.

A failed check raises `DecodeError` with a short `reason` (the kinds of `services.input_guard`)
so the message is rejected and counted, never applied.
"""

from __future__ import annotations

import math

import numpy as np
from google.protobuf.message import DecodeError as _PbDecodeError

from services.keys import DecodeError, robot_index
from services.schemas import SCHEMA_VERSION

MAX_PAYLOAD_BYTES = 8 * 1024 * 1024
"""Anything larger is rejected before parsing (actor weights are well below this)."""
MAX_ABS_VALUE = 1e6
"""Coordinates, velocities and rewards beyond this are nonsense, not data."""


def parse(cls, payload, key: str):
    """`payload` parsed as protobuf message `cls`, of the current schema version, within the size limit."""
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


def check_finite(name: str, values, key: str, bound: float = MAX_ABS_VALUE) -> None:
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


def check_finite_scalars(name: str, values, key: str, bound: float = MAX_ABS_VALUE) -> None:
    """The same check for a handful of floats, without numpy (the per-step hot path)."""
    for v in values:
        if not -bound <= v <= bound:
            if not math.isfinite(v):
                raise DecodeError("nonfinite", f"{name} has NaN or infinite values", key)
            raise DecodeError("range", f"{name} beyond +-{bound:g}", key)


_VALID_ROBOT_IDS: set[str] = set()
"""Robot ids `robot_index` accepted already (a service sees the same few every step); bounded."""


def check_robot(msg_robot: str, expected: str | None, key: str) -> None:
    """A robot id present and well formed, and the one the key names when `expected` is given."""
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


def check_ranges(ranges: np.ndarray, key: str, n_beams: int | None, range_max_m: float | None) -> None:
    """A scan of `n_beams` (when given) readings within [0, range_max_m]."""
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
