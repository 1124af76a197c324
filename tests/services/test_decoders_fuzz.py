"""Every decoder, on any input: a message that passes every check, or `DecodeError` — never another
exception (which would escape a service's callback or drain loop), never a message that breaks
its schema (a reader would trip over it later)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from services import messages as msg

KEYS = {"scan": "hnrn/w0/robot0/scan", "pose": "hnrn/w0/robot0/pose", "goal": "hnrn/w0/robot0/goal",
        "state": "hnrn/w0/robot0/state", "cmd_vel": "hnrn/w0/robot0/cmd_vel",
        "experience": "hnrn/w0/robot0/experience", "clock": "hnrn/w0/clock", "events": "hnrn/w0/events",
        "scene": "hnrn/w0/scene", "actor": "hnrn/w0/learner/actor", "diagnostics": "hnrn/w0/robot0/diagnostics",
        "consumed": "hnrn/w0/learner/consumed"}
FAST = settings(max_examples=300, deadline=None, database=None, suppress_health_check=list(HealthCheck))


def _valid() -> dict[str, bytes]:
    """One valid payload per topic: the seeds the mutations start from."""
    ranges = np.full(360, 1.0)
    exp = msg.Experience(0, 1, 0, "robot0", "w0", 0, obs=np.zeros((2, 60), np.float32),
                         action=np.zeros((2, 2), np.float32), reward=np.zeros(2, np.float32),
                         next_obs=np.zeros((2, 60), np.float32), terminated=np.zeros(2, bool), truncated=np.zeros(2, bool))
    return {
        "scan": msg.encode_scan(1, "robot0", ranges, 0.0, 0.0, 0.0),
        "pose": msg.encode_pose(1, 1.0, 2.0, 0.5), "goal": msg.encode_pose(1, 1.0, 2.0),
        "state": msg.encode_state_values(1, 1, 0, "robot0", 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 0.2, 0, 3.5, False, 0,
                                         0.0, 0.0, ranges),
        "cmd_vel": msg.encode_cmd_vel(msg.CmdVel(1, 1, 0, "robot0", 0.1, 0.0)),
        "experience": msg.encode_experience(exp),
        "clock": msg.encode_clock(msg.Clock(1, 1, 0, "lockstep", 4, 4, False, 0)),
        "events": msg.encode_event(msg.Event(1, 1, 0, "episode_end", "", {"metrics": {"success": True}})),
        "scene": msg.encode_scene(1, np.zeros((1, 3)), np.full(1, 0.2), np.zeros((1, 2)), np.zeros(1), np.zeros((0, 3)),
                                  np.zeros((0, 5)), 5.0),
        "actor": msg.encode_actor(1, {"w0": np.zeros((2, 2), np.float32), "b0": np.zeros(2, np.float32)}),
        "diagnostics": msg.encode_diagnostics(msg.Diagnostics(1, "robot0", "agent", 1, {"size": 2})),
        "consumed": msg.encode_consumed(msg.Consumed(300_000_000, 3, 0, "w0", 10, 12)),
    }


VALID = _valid()


def _check(topic: str, data: bytes) -> None:
    """Decode; DecodeError is the only refusal, and what passes keeps its schema."""
    try:
        m = msg.DECODERS[topic](data, KEYS[topic])
    except msg.DecodeError as exc:
        assert exc.reason in {"truncated", "schema", "size", "nonfinite", "range", "unknown_robot", "wrong_key",
                              "oversize"}, exc.reason
        return
    if topic == "events":
        assert m.kind in msg.EVENT_KINDS and isinstance(m.detail, dict)
        if m.kind == "episode_end":
            assert isinstance(m.detail.get("metrics", {}), dict)
        if m.robot:
            msg.robot_index(m.robot)
    elif topic == "clock":
        assert m.mode in ("lockstep", "realtime") and m.live_robots <= m.n_robots
    elif topic in ("state", "cmd_vel"):
        msg.robot_index(m.robot)  # a well-formed id: without `robot=` the decoders take any robot's message
        assert all(math.isfinite(v) for v in (m.v_mps, m.w_rps))
    elif topic == "experience":
        assert m.world in ("", "w0") and np.all(np.isfinite(m.reward)) and np.all(np.abs(m.action) <= 1.0 + 1e-6)
    elif topic == "actor":
        assert m.params and all(np.all(np.isfinite(a)) for a in m.params.values())
    elif topic == "diagnostics":
        assert all(isinstance(v, int) and v >= 0 for v in m.rejected.values())
    elif topic == "consumed":
        assert m.world == "w0" and m.step <= m.stamp_ns


def test_every_seed_payload_decodes():
    for topic, data in VALID.items():
        if data:
            msg.DECODERS[topic](data, KEYS[topic])


@pytest.mark.parametrize("topic", sorted(KEYS))
@FAST
@given(data=st.binary(max_size=600))
def test_random_bytes_are_refused_or_valid(topic, data):
    _check(topic, data)


@pytest.mark.parametrize("topic", sorted(KEYS))
@FAST
@given(st.data())
def test_mutated_valid_payloads_are_refused_or_valid(topic, data):
    base = bytearray(VALID[topic])
    if not base:
        pytest.skip("no seed payload")
    for _ in range(data.draw(st.integers(1, 4))):
        op = data.draw(st.sampled_from(["flip", "cut", "insert"]))
        i = data.draw(st.integers(0, max(0, len(base) - 1)))
        if op == "flip" and base:
            base[i] ^= 1 << data.draw(st.integers(0, 7))
        elif op == "cut":
            del base[i:i + data.draw(st.integers(1, 8))]
        else:
            base[i:i] = data.draw(st.binary(min_size=1, max_size=8))
    _check(topic, bytes(base))


json_values = st.recursive(st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=5),
                           lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=5), inner, max_size=3),
                           max_leaves=8)


@FAST
@given(kind=st.sampled_from(list(msg.EVENT_KINDS) + ["bogus", ""]), robot=st.sampled_from(["", "robot1", "robot01", "x"]),
       detail=json_values, metrics=json_values)
def test_event_details_of_any_json_are_refused_or_valid(kind, robot, detail, metrics):
    for d in (detail, {"metrics": metrics}, {"hit": metrics}, {"rejected": metrics}):
        raw = msg.EventPb(stamp_ns=1, step=1, episode=0, kind=kind, robot=robot, detail_json=json.dumps(d),
                          schema_version=msg.SCHEMA_VERSION).SerializeToString()
        _check("events", raw)


def test_the_issue_event_is_refused():
    raw = msg.EventPb(kind="episode_end", detail_json="[1]", schema_version=msg.SCHEMA_VERSION).SerializeToString()
    with pytest.raises(msg.DecodeError, match="JSON object"):
        msg.decode_event(raw, KEYS["events"])
    bad_metrics = msg.encode_event(msg.Event(0, 0, 0, "episode_end", "", {"metrics": [1]}))
    with pytest.raises(msg.DecodeError, match="metrics"):
        msg.decode_event(bad_metrics, KEYS["events"])


@FAST
@given(mode=st.text(max_size=10), n=st.integers(0, 2**32 - 1), live=st.integers(0, 2**32 - 1))
def test_clock_fields_are_checked(mode, n, live):
    raw = msg.ClockPb(mode=mode, n_robots=n, live_robots=live, schema_version=msg.SCHEMA_VERSION).SerializeToString()
    _check("clock", raw)


@FAST
@given(sha=st.text(max_size=70), names=st.lists(st.sampled_from(["", "w0", "b0"]), min_size=1, max_size=3))
def test_actor_names_and_digest_are_checked(sha, names):
    m = msg.ActorWeightsPb(version=1, sha256=sha, schema_version=msg.SCHEMA_VERSION)
    for name in names:
        m.tensors.add(name=name, shape=[1], dtype="float32", data=np.zeros(1, "<f4").tobytes())
    _check("actor", m.SerializeToString())


def test_experience_of_another_world_is_refused():
    m = msg.ExperiencePb()
    m.ParseFromString(VALID["experience"])
    m.world = "w1"
    with pytest.raises(msg.DecodeError, match="world"):
        msg.decode_experience(m.SerializeToString(), KEYS["experience"])


@settings(max_examples=200, deadline=None, database=None)
@given(data=st.one_of(st.none(), st.binary(max_size=40)))
def test_attachments_of_any_size(data):
    got = msg.decode_attachment(data)
    assert got is None or (len(got) == 3 and all(isinstance(v, int) for v in got))
