"""The cmd_vel encoder is byte for byte protobuf's (what the recorder stores and every
decoder reads): zero fields omitted, -0.0 written, NaN/inf, big varints, any robot id; values
protobuf rejects still raise."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from services import messages as msg


def protobuf_bytes(stamp, step, episode, robot, v, w, version, compute):
    return msg.CmdVelPb(stamp_ns=stamp, step=step, episode=episode, robot=robot, v_mps=v, w_rps=w,
                        weight_version=version, compute_us=min(int(compute), 2 ** 32 - 1),
                        schema_version=msg.SCHEMA_VERSION).SerializeToString()


def edge(bits):
    return st.one_of(st.just(0), st.just(1), st.just(127), st.just(128), st.just(2 ** bits - 1),
                     st.integers(0, 2 ** bits - 1))


doubles = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([0.0, -0.0, 1.0, -1.0, 5e-324]))


@settings(max_examples=500, deadline=None)
@given(stamp=edge(64), step=edge(32), episode=edge(32), version=edge(64), compute=st.integers(0, 2 ** 40),
       robot=st.one_of(st.sampled_from(["robot0", "robot31", "robot1234", ""]), st.text(max_size=20)),
       v=doubles, w=doubles)
def test_hand_encoding_is_protobufs(stamp, step, episode, version, compute, robot, v, w):
    want = protobuf_bytes(stamp, step, episode, robot, v, w, version, compute)
    assert msg.encode_cmd_vel_values(stamp, step, episode, robot, v, w, version, compute) == want
    assert msg.encode_cmd_vel(msg.CmdVel(stamp, step, episode, robot, v, w, version, compute)) == want


def test_round_trip_and_what_protobuf_rejects_still_raises():
    c = msg.CmdVel(1_700_000_000_123_456_789, 299, 2, "robot7", -0.0, 0.75, 3, 812)
    data = msg.encode_cmd_vel(c)
    back = msg.decode_cmd_vel(data, "hnrn/w0/robot7/cmd_vel", robot="robot7")
    assert back == c and math.copysign(1.0, back.v_mps) == -1.0
    for bad in (dict(step=-1), dict(step=2 ** 32), dict(stamp=2 ** 64), dict(episode=-3)):
        args = dict(stamp=1, step=1, episode=0) | bad
        with pytest.raises((ValueError, TypeError)):
            protobuf_bytes(args["stamp"], args["step"], args["episode"], "robot0", 0.1, 0.2, 0, 0)
        with pytest.raises((ValueError, TypeError)):
            msg.encode_cmd_vel_values(args["stamp"], args["step"], args["episode"], "robot0", 0.1, 0.2, 0, 0)
    # numpy scalars and bools take protobuf's own path and give its bytes
    import numpy as np
    assert msg.encode_cmd_vel_values(np.uint64(5), 1, 0, "robot0", np.float64(0.5), 0.25) == protobuf_bytes(5, 1, 0, "robot0", 0.5, 0.25, 0, 0)


def test_an_agents_command_takes_the_hand_path():
    """The agent hands Python floats over, and its command is what protobuf writes."""
    import numpy as np
    from services.agent import command

    v, w = command(np.array([[0.5, -2.0]]), float(1.0), float(1.0))
    assert type(v) is float and type(w) is float
    assert msg.encode_cmd_vel_values(10, 1, 0, "robot2", v, w, 0, 57) == protobuf_bytes(10, 1, 0, "robot2", v, w, 0, 57)
