"""Codec round trips and typed rejection of bad payloads (services/messages.py)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from services import messages as msg

KEY = "hnrn/w0/robot3/{}"
finite = st.floats(-1e3, 1e3, allow_nan=False)


def state(**kw) -> msg.RobotState:
    base = dict(stamp_ns=1_200_000_000, step=12, episode=1, robot="robot3", x=1.25, y=-2.5, yaw=0.3, v_mps=0.5,
                w_rps=-0.2, goal_x=4.0, goal_y=-1.0, radius_m=0.225, status=msg.STATUS_ACTIVE, range_max_m=3.5,
                final=False, seed=7)
    base.update(kw)
    return msg.RobotState(**base)


@given(x=finite, y=finite, yaw=st.floats(-math.pi, math.pi), v=finite, w=finite, step=st.integers(0, 2**31))
@settings(max_examples=50, deadline=None)
def test_state_round_trip_is_exact(x, y, yaw, v, w, step):
    s = state(x=x, y=y, yaw=yaw, v_mps=v, w_rps=w, step=step)
    assert msg.decode_state(msg.encode_state(s), KEY.format("state"), robot="robot3") == s


def test_scan_round_trip_keeps_ranges_exact_and_pose():
    rng = np.random.default_rng(0)
    ranges = rng.uniform(0.12, 3.5, 360)
    out = msg.decode_scan(msg.encode_scan(5, "robot3", ranges, 1.0, -2.0, 2.5), KEY.format("scan"), n_beams=360, range_max_m=3.5)
    assert np.array_equal(out.ranges, ranges)
    assert out.stamp_ns == 5 and out.robot == "robot3"
    assert out.pose[:2] == (1.0, -2.0) and abs(out.pose[2] - 2.5) < 1e-12


def test_cmd_clock_event_pose_round_trips():
    c = msg.CmdVel(100, 3, 0, "robot3", 0.75, -1.0, weight_version=4, compute_us=123)
    assert msg.decode_cmd_vel(msg.encode_cmd_vel(c), KEY.format("cmd_vel"), robot="robot3") == c
    k = msg.Clock(100, 3, 0, "lockstep", 4, 4, False, 99)
    assert msg.decode_clock(msg.encode_clock(k)) == k
    e = msg.Event(100, 3, 0, "episode_end", "", {"metrics": {"success": True}, "steps": 3})
    assert msg.decode_event(msg.encode_event(e)) == e
    stamp, x, y, yaw = msg.decode_pose(msg.encode_pose(7, 1.5, 2.5, -3.0))
    assert (stamp, x, y) == (7, 1.5, 2.5) and abs(yaw + 3.0) < 1e-12


def test_experience_round_trip():
    rng = np.random.default_rng(1)
    e = msg.Experience(1, 2, 0, "robot3", "w0", 5, obs=rng.random((4, 60), np.float32),
                       action=rng.uniform(-1, 1, (4, 2)).astype(np.float32), reward=rng.random(4, np.float32),
                       next_obs=rng.random((4, 60), np.float32), terminated=np.array([0, 0, 1, 0], bool),
                       truncated=np.array([0, 1, 0, 0], bool))
    out = msg.decode_experience(msg.encode_experience(e), KEY.format("experience"), obs_dim=60)
    for name in ("obs", "action", "reward", "next_obs", "terminated", "truncated"):
        assert np.array_equal(getattr(out, name), getattr(e, name)), name
    assert out.rows == 4 and out.weight_version == 5


def test_actor_round_trip_and_hash():
    from services.weights_verify import params_sha256

    params = {"w0": np.arange(6, dtype=np.float32).reshape(2, 3), "b0": np.ones(2, np.float32)}
    out = msg.decode_actor(msg.encode_actor(3, params, updates=10))
    assert out.version == 3 and out.sha256 == params_sha256(params)
    assert all(np.array_equal(out.params[k], params[k]) for k in params)


def test_consumed_round_trip():
    c = msg.Consumed(1_200_000_000, 7, 2, "w0", updates=40, rows=96)
    key = msg.consumed_key("w0")
    assert key == "hnrn/w0/learner/consumed"
    assert msg.decode_consumed(msg.encode_consumed(c), key) == c
    assert msg.decode_any(key, msg.encode_consumed(c)) == c
    assert msg.message_type_for_key(key).schema_name == "hnrn.v1.Consumed"


@pytest.mark.parametrize("field, value, reason", [
    ("world", "w1", "wrong_key"),  # another world's progress on w0's key
    ("world", "", "truncated"),
    ("step", 5, "range"),  # a step beyond its own stamp (ns): no tick has that
    ("schema_version", 2, "schema"),
])
def test_bad_consumed_payloads_are_refused(field, value, reason):
    fields = dict(stamp_ns=3, step=0, episode=0, world="w0", updates=1, rows=4, schema_version=msg.SCHEMA_VERSION)
    fields[field] = value
    with pytest.raises(msg.DecodeError) as info:
        msg.decode_consumed(msg.ConsumedPb(**fields).SerializeToString(), msg.consumed_key("w0"))
    assert info.value.reason == reason


@pytest.mark.parametrize("payload", [b"\xff\xff\xff\xff", b"\x0a\x05ab", bytes(range(7, 40))])
def test_garbage_is_a_typed_decode_error(payload):
    for decode in (msg.decode_state, msg.decode_cmd_vel, msg.decode_scan, msg.decode_experience, msg.decode_consumed):
        with pytest.raises(msg.DecodeError) as info:
            decode(payload, KEY.format("x"))
        assert info.value.reason in ("truncated", "schema", "size", "range", "unknown_robot", "wrong_key", "nonfinite")


def test_bad_values_are_rejected_with_their_reason():
    k = KEY.format("cmd_vel")
    good = msg.CmdVel(1, 1, 0, "robot3", 0.5, 0.1)

    def reason(payload, **kw):
        with pytest.raises(msg.DecodeError) as info:
            msg.decode_cmd_vel(payload, k, **kw)
        return info.value.reason

    assert reason(msg.encode_cmd_vel(msg.CmdVel(1, 1, 0, "robot3", float("nan"), 0.0))) == "nonfinite"
    assert reason(msg.encode_cmd_vel(msg.CmdVel(1, 1, 0, "robot3", 1e9, 0.0))) == "range"
    assert reason(msg.encode_cmd_vel(good), robot="robot4") == "wrong_key"
    assert reason(msg.encode_cmd_vel(msg.CmdVel(1, 1, 0, "rob", 0.5, 0.0))) == "unknown_robot"
    with pytest.raises(msg.DecodeError) as info:
        msg.decode_scan(msg.encode_scan(1, "robot3", np.ones(10), 0, 0, 0), KEY.format("scan"), n_beams=360)
    assert info.value.reason == "size"
    with pytest.raises(msg.DecodeError) as info:
        msg.decode_scan(msg.encode_scan(1, "robot3", np.full(360, np.inf), 0, 0, 0), KEY.format("scan"))
    assert info.value.reason == "nonfinite"
    with pytest.raises(msg.DecodeError) as info:
        msg.decode_cmd_vel(b"\x00" * (msg.MAX_PAYLOAD_BYTES + 1), k)
    assert info.value.reason == "oversize"


def test_keys_and_types():
    assert msg.robot_key("w0", "robot3", "scan") == "hnrn/w0/robot3/scan"
    assert msg.parse_key("hnrn/w0/robot3/scan") == ("w0", "robot3", "scan")
    assert msg.parse_key("hnrn/w0/clock") == ("w0", None, "clock")
    assert msg.message_type_for_key("hnrn/w0/robot3/scan").schema_name == "foxglove.LaserScan"
    assert msg.message_type_for_key("hnrn/w0/robot3/pose").schema_name == "foxglove.PoseInFrame"
    assert msg.message_type_for_key("hnrn/w0/scene").schema_name == "foxglove.SceneUpdate"
    assert msg.message_type_for_key("hnrn/w0/learner/actor").schema_name == "hnrn.v1.ActorWeights"
    assert msg.message_type_for_key("hnrn/w0/robot3/nonsense") is None
    assert msg.robot_index("robot12") == 12
    for bad in ("robot", "robot01", "r1", "robot-1"):
        with pytest.raises(msg.DecodeError):
            msg.robot_index(bad)
    with pytest.raises(ValueError):
        msg.robot_key("w/0", "robot1", "scan")
    att = msg.encode_attachment(123, 4, 5)
    assert msg.decode_attachment(att) == (123, 4, 5) and msg.decode_attachment(b"xx") is None
    assert msg.stamp_ns(3, 0.1) == 300_000_000


def test_scene_draws_every_robot_target_and_obstacle():
    poses = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    upd = msg.decode_scene(msg.encode_scene(5, poses, np.array([0.2, 0.3]), np.array([[2.0, 2.0], [3.0, 3.0]]),
                                            np.array([0, 2]), np.array([[1.0, -1.0, 0.3]]), np.zeros((1, 5)), 6.0))
    ents = {e.id: e for e in upd.entities}
    assert len(ents["robots"].cylinders) == 2 and len(ents["targets"].spheres) == 2
    assert len(ents["obstacles"].cylinders) == 1 and len(ents["obstacles"].cubes) == 1
    assert ents["robots"].cylinders[1].size.x == pytest.approx(0.6)


def _plain_state_bytes(s) -> bytes:
    m = msg.RobotStatePb(stamp_ns=s.stamp_ns, step=s.step, episode=s.episode, robot=s.robot, x=s.x, y=s.y, yaw=s.yaw,
                         v_mps=s.v_mps, w_rps=s.w_rps, goal_x=s.goal_x, goal_y=s.goal_y, radius_m=s.radius_m,
                         status=s.status, range_max_m=s.range_max_m, final=s.final, seed=s.seed,
                         schema_version=msg.SCHEMA_VERSION, applied_v_mps=s.applied_v_mps, applied_w_rps=s.applied_w_rps)
    m.ranges.extend(s.ranges.tolist())
    return m.SerializeToString()


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 800), st.integers(0, 2**40), st.floats(-10, 10), st.integers(0, 2**31))
def test_state_with_raw_ranges_is_byte_for_byte_protobufs_and_decodes_back(n, stamp, x, seed):
    """The scan goes on the wire as raw packed doubles: exactly what protobuf itself writes, and
    the fast decode gives exactly what the plain parse gives."""
    ranges = np.random.default_rng(seed).uniform(0.0, 3.5, n)
    s = msg.RobotState(stamp, 3, 1, "robot2", x, 0.5, 0.25, 0.1, -0.2, 1.0, 2.0, 0.2, 0, 3.5, False, seed, 0.3, 0.0, ranges)
    data = msg.encode_state(s)
    assert data == _plain_state_bytes(s)
    if n:
        fast = msg.decode_state(data, "hnrn/w0/robot2/state", robot="robot2", n_beams=n)
        plain = msg.decode_state(data, "hnrn/w0/robot2/state", robot="robot2")
        assert fast == dataclasses.replace(plain, ranges=fast.ranges)
        assert np.array_equal(fast.ranges, ranges) and np.array_equal(plain.ranges, ranges)


def test_state_with_ranges_split_over_two_chunks_decodes_as_protobuf_does():
    """Protobuf concatenates repeated chunks: a payload with ranges in its head and a full-size
    tail is not the fast layout, and must be read (and rejected for its size) like protobuf reads it."""
    head = msg.RobotStatePb(robot="robot1", radius_m=0.2, range_max_m=3.5, schema_version=msg.SCHEMA_VERSION, ranges=[1.0] * 4)
    tail = msg.RobotStatePb(ranges=[2.0] * 360)
    data = head.SerializeToString() + tail.SerializeToString()
    with pytest.raises(msg.DecodeError) as e:
        msg.decode_state(data, "hnrn/w0/robot1/state", robot="robot1", n_beams=360)
    assert e.value.reason == "size"
    assert msg.decode_state(data, "hnrn/w0/robot1/state", robot="robot1", n_beams=364).ranges.tolist() == [1.0] * 4 + [2.0] * 360


def test_diagnostics_round_trip_and_rejects_bad_counts():
    d = msg.Diagnostics(5, "robot3", "agent robot3", 10, {"truncated": 2, "nonfinite": 1}, 4, 9, 77)
    back = msg.decode_diagnostics(msg.encode_diagnostics(d), "hnrn/w0/robot3/diagnostics")
    assert back == d and back.rejected_total == 3
    assert msg.message_type_for_key("hnrn/w0/robot3/diagnostics").topic == "diagnostics"
    bad = msg.DiagnosticsPb(robot="robot3", rejected_json='{"truncated": -1}', rejected_total=-1 & (2**64 - 1),
                            schema_version=msg.SCHEMA_VERSION).SerializeToString()
    with pytest.raises(msg.DecodeError):
        msg.decode_diagnostics(bad, "hnrn/w0/robot3/diagnostics")
    with pytest.raises(msg.DecodeError):  # robot3's report on robot4's key
        msg.decode_diagnostics(msg.encode_diagnostics(d), "hnrn/w0/robot4/diagnostics")
