"""Bad input on the keys not covered by test_fuzz_live / test_fuzz_learner: the learner's events, the
world's liveliness, and everything the recorder and the Foxglove bridge take in.

A lockstep circle-2 world (w1) with its two agents, a learner, a recorder and a Foxglove bridge
run while hypothesis puts malformed events on `hnrn/w0/events` (random bytes, a detail that is
not a JSON object — the JSON `[1]` that once killed the learner —, metrics that are not an
object, unknown kinds and robot ids) between valid `episode_end` events, arbitrary payloads and
attachments on arbitrary `hnrn/**` keys, and liveliness tokens of robots the world does not have.
Every service must be alive at the end and stop cleanly; the learner must have counted exactly
the valid episode ends and rejected exactly the bad events; the recorder must hold every message
put; the world's episode must be the in-process one.
"""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from services import messages as msg
from services.transport import free_port
from tools.faults import Cluster, Observer

pytestmark = pytest.mark.slow
EVENTS = msg.world_key("w0", "events")


def _event(kind="episode_end", robot="", detail_json='{"metrics": {"success": true}}', version=msg.SCHEMA_VERSION):
    return msg.EventPb(stamp_ns=1, step=1, episode=0, kind=kind, robot=robot, detail_json=detail_json,
                       schema_version=version).SerializeToString()


@st.composite
def event(draw):
    """(payload, valid): an event for the learner's `hnrn/*/events` subscriber."""
    kind = draw(st.sampled_from(["valid", "valid", "random", "truncated", "list", "metrics", "kind", "robot", "json",
                                 "version"]))
    if kind == "valid":
        return _event(detail_json=json.dumps({"metrics": {"success": draw(st.booleans())}})), True
    bad = {
        "random": lambda: draw(st.binary(min_size=1, max_size=200)),
        "truncated": lambda: (lambda full: full[:draw(st.integers(1, len(full) - 1))])(_event()),
        "list": lambda: _event(detail_json=draw(st.sampled_from(["[1]", "1", '"x"', "null", "true"]))),
        "metrics": lambda: _event(detail_json=json.dumps({"metrics": draw(st.sampled_from([[1], 1, "x", None]))})),
        "kind": lambda: _event(kind=draw(st.sampled_from(["", "episode-end", "bogus"]))),
        "robot": lambda: _event(kind="lost", robot=draw(st.sampled_from(["robotX", "robot01", "x/y"]))),
        "json": lambda: _event(detail_json=draw(st.sampled_from(["{", "{'a': 1}", "[" * 5000]))),
        "version": lambda: _event(version=draw(st.integers(2, 99))),
    }[kind]()
    return bad, False


keys = st.one_of(st.sampled_from(["hnrn/w0/robot0/state", "hnrn/w0/robot0/scan", "hnrn/w0/clock", "hnrn/w0/scene",
                                  "hnrn/w0/learner/actor", "hnrn/w0/robot3/diagnostics", "hnrn/w0/robot0/cmd_vel"]),
                 st.lists(st.text("abcdefgh0123456789_-", min_size=1, max_size=8), min_size=1, max_size=4)
                 .map(lambda parts: "hnrn/fz/" + "/".join(parts)))


def test_bad_input_on_every_other_key_is_dropped_and_nothing_dies(tmp_path):
    import zenoh

    from hnrn_core.policies.registry import make_policy
    from hnrn_core.rollout import run_scenario

    rec = tmp_path / "fuzz.mcap"
    valid_ends = bad_events = recorded_puts = 0
    with Cluster(tmp_path / "logs") as cluster, Observer(cluster.endpoint, world="w1", states=False) as obs:
        cluster.start("learner", "learner", ["--worlds", "w0", "--learning-starts", "1000000",
                                             "--result", str(tmp_path / "learner.json")])
        cluster.start("recorder", "recorder", ["--output", str(rec), "--world", "w1"])
        cluster.start("foxglove", "foxglove", ["--port", str(free_port())])
        for r in ("robot0", "robot1"):
            cluster.start(r, "agent", ["--world", "w1", "--robot", r, "--policy", "target"])
        obs.wait_for(lambda s: {("w0", "learner"), ("w1", "recorder"), ("w1", "robot0"), ("w1", "robot1")} <= s.live,
                     120, "learner, recorder and agents live")
        tokens = [obs.session.liveliness().declare_token(f"hnrn/w1/{who}/alive") for who in ("robot99", "bogus", "robot01")]
        cluster.start("world", "world", ["--world", "w1", "--scenario", "circle-2", "--seed", "0", "--episodes", "0",
                                         "--max-steps", "60", "--result", str(tmp_path / "world.json")])
        obs.wait_for(lambda s: len(s.clock) > 3, 60, "the world to step")

        def put(key, payload, attachment=None):
            obs.session.put(key, payload, attachment=attachment, congestion_control=zenoh.CongestionControl.BLOCK)

        @settings(max_examples=400, deadline=None, database=None, suppress_health_check=list(HealthCheck))
        @given(st.data())
        def send(data):
            nonlocal valid_ends, bad_events, recorded_puts
            if data.draw(st.booleans()):
                payload, valid = data.draw(event())
                put(EVENTS, payload)
                valid_ends += valid
                bad_events += not valid
            else:
                put(data.draw(keys), data.draw(st.binary(max_size=300)), data.draw(st.one_of(st.none(), st.binary(max_size=20))))
            recorded_puts += 1

        send()
        for t in tokens:
            t.undeclare()
        # the world's episodes go on; wait for one that started after the last bad message
        t_sent = time.monotonic()
        obs.wait_for(lambda s: any(e.kind == "episode_end" and t > t_sent for t, e in s.events), 90, "an episode end")
        for name in ("world", "robot0", "robot1", "learner", "recorder", "foxglove"):
            assert cluster.alive(name), f"{name} died under fuzzing: {cluster.log(name)}"
        assert cluster.stop("world") == 0, cluster.log("world")
        world_ends = len(obs.events("episode_end"))
        for name in ("robot0", "robot1", "foxglove"):
            assert cluster.stop(name) == 0, cluster.log(name)
        assert cluster.stop("learner", timeout_s=30) == 0, cluster.log("learner")
        assert cluster.stop("recorder", timeout_s=30) == 0, cluster.log("recorder")
        learner_log = cluster.log("learner", 50)
    stats = json.loads((tmp_path / "learner.json").read_text())
    # the learner listens to every world's events: ours on w0 and the world's own on w1
    assert stats["episodes_seen"] == valid_ends + world_ends, (stats["episodes_seen"], valid_ends, world_ends)
    assert sum(stats["rejected"].values()) == bad_events, (stats["rejected"], bad_events)
    assert "Traceback" not in learner_log, learner_log
    from mcap.reader import make_reader

    with open(rec, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        on_w0_or_fz = sum(n for cid, n in summary.statistics.channel_message_counts.items()
                          if summary.channels[cid].topic.startswith(("hnrn/w0/", "hnrn/fz/")))
    assert on_w0_or_fz == recorded_puts, (on_w0_or_fz, recorded_puts)
    result = json.loads((tmp_path / "world.json").read_text())
    ref = run_scenario("circle-2", make_policy("target"), result["episodes"][0]["seed"], max_steps=60)
    first = result["episodes"][0]
    assert first["lost"] == 0 and first["steps"] == ref.world.state.step
    np.testing.assert_allclose(np.array(first["final_pose"]), ref.world.state.pose(), atol=1e-9, rtol=0)
