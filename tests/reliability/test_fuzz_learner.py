"""Bad experience at a live learner: rejected and counted, never added to the replay buffer.

Hypothesis interleaves valid batches (known row counts) with malformed ones (random and
truncated bytes, wrong sizes and dimensions, NaN, actions outside [-1, 1], another robot's
batch on this key, unknown robots, another schema version). The learner must end with exactly
the valid rows in its buffer and every bad message in its rejection counts.
"""

from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from services import messages as msg
from tools.faults import Cluster, Observer

pytestmark = pytest.mark.slow
D = 60  # the actor input size the learner expects (--variant hnrn: numpy_actor.ACTOR_BEAMS)


def _batch(rows, robot="robot0", dim=D, action=0.5, reward=0.1):
    return msg.Experience(0, 0, 0, robot, "w0", 0, obs=np.full((rows, dim), 0.5, np.float32),
                          action=np.full((rows, 2), action, np.float32), reward=np.full(rows, reward, np.float32),
                          next_obs=np.full((rows, dim), 0.5, np.float32), terminated=np.zeros(rows, bool),
                          truncated=np.zeros(rows, bool))


@st.composite
def experience(draw):
    """(key, payload, valid rows or 0 for a bad message)."""
    r = draw(st.sampled_from(["robot0", "robot1", "robot2"]))
    key = msg.robot_key("w0", r, "experience")
    rows = draw(st.integers(1, 12))
    kind = draw(st.sampled_from(["valid", "valid", "random", "truncated", "dim", "bytes", "nan", "action",
                                 "wrong_key", "unknown", "schema"]))
    if kind == "valid":
        return key, msg.encode_experience(_batch(rows, r)), rows
    if kind == "random":
        return key, draw(st.binary(min_size=1, max_size=400)), 0
    if kind == "truncated":
        full = msg.encode_experience(_batch(rows, r))
        return key, full[:draw(st.integers(1, len(full) - 1))], 0
    if kind == "dim":
        return key, msg.encode_experience(_batch(rows, r, dim=draw(st.sampled_from([1, 59, 61, 360])))), 0
    if kind == "bytes":  # rows field says one thing, the arrays another
        m = msg.ExperiencePb()
        m.ParseFromString(msg.encode_experience(_batch(rows, r)))
        m.rows = rows + draw(st.integers(1, 5))
        return key, m.SerializeToString(), 0
    if kind == "nan":
        return key, msg.encode_experience(_batch(rows, r, reward=draw(st.sampled_from([math.nan, math.inf])))), 0
    if kind == "action":
        return key, msg.encode_experience(_batch(rows, r, action=draw(st.floats(1.01, 1e30)))), 0
    if kind == "wrong_key":
        return key, msg.encode_experience(_batch(rows, "robot3" if r != "robot3" else "robot0")), 0
    if kind == "unknown":
        other = draw(st.sampled_from(["robotX", "robot01", "bob"]))
        return f"hnrn/w0/{other}/experience", msg.encode_experience(_batch(rows, other)), 0
    m = msg.ExperiencePb()
    m.ParseFromString(msg.encode_experience(_batch(rows, r)))
    m.schema_version = draw(st.integers(2, 50))
    return key, m.SerializeToString(), 0


def test_learner_keeps_exactly_the_valid_rows(tmp_path):
    import zenoh

    valid_rows = bad = 0
    with Cluster(tmp_path) as cluster, Observer(cluster.endpoint, states=False, cmds=False) as obs:
        cluster.start("learner", "learner", ["--worlds", "w0", "--variant", "hnrn", "--learning-starts", "1000000",
                                             "--result", str(tmp_path / "learner.json")])
        deadline = time.monotonic() + 90
        while "hnrn/w0/learner/alive" not in obs.live_tokens() and time.monotonic() < deadline:
            time.sleep(0.2)
        time.sleep(0.3)

        @settings(max_examples=600, deadline=None, database=None, suppress_health_check=list(HealthCheck))
        @given(experience())
        def send(example):
            nonlocal valid_rows, bad
            key, payload, rows = example
            obs.session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)
            valid_rows += rows
            bad += rows == 0

        send()
        time.sleep(3.0)  # delivered in order; the learner counts in its callback
        assert cluster.stop("learner", timeout_s=30) == 0, cluster.log("learner")
    stats = json.loads((tmp_path / "learner.json").read_text())
    assert stats["rows"] == valid_rows
    assert sum(stats["rejected"].values()) == bad, (stats["rejected"], bad)
    assert stats["updates"] == 0
