"""The agents' step link is Zenoh's low-latency transport; what that needs of the configs."""

import json

from services.transport import LOWLATENCY_STATE_LIMIT, ZenohConfig, zenoh_config


def test_a_low_latency_session_has_no_qos():
    conf = zenoh_config(ZenohConfig(lowlatency=True))
    assert json.loads(conf.get_json("transport/unicast/lowlatency")) is True
    assert json.loads(conf.get_json("transport/unicast/qos/enabled")) is False  # zenoh refuses lowlatency with QoS
    assert json.loads(conf.get_json("low_pass_filter")) == []  # only the router filters


def test_the_router_drops_states_a_low_latency_link_cannot_carry():
    conf = zenoh_config(ZenohConfig(mode="router", connect=[], listen=["tcp/127.0.0.1:7447"], lowlatency=True))
    (rule,) = json.loads(conf.get_json("low_pass_filter"))
    assert rule["key_exprs"] == ["hnrn/*/*/state"] and rule["flows"] == ["egress"] and rule["messages"] == ["put"]
    assert rule["size_limit"] == LOWLATENCY_STATE_LIMIT < 49152  # the low-latency batch, headers not included


def test_an_ordinary_session_is_unchanged():
    conf = zenoh_config(ZenohConfig())
    assert json.loads(conf.get_json("transport/unicast/lowlatency")) is False
    assert json.loads(conf.get_json("low_pass_filter")) == []


def test_a_world_state_is_far_below_what_the_router_passes():
    """The world's largest state (its laser's beams, the longest robot id, every field at its
    widest) must pass the router's filter, with room to spare."""
    import numpy as np

    from hnrn_core.config import WorldConfig
    from services import messages as msg

    beams = WorldConfig().lidar.n_beams
    payload = msg.encode_state_values(2**63, 2**31, 2**31, "robot99999", -1e300, -1e300, -1e300, -1e300, -1e300,
                                      -1e300, -1e300, 1e300, 3, 1e300, True, 2**63, -1e300, -1e300,
                                      np.full(beams, 3.5))
    assert len(payload) < LOWLATENCY_STATE_LIMIT / 10, len(payload)
