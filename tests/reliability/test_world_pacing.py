"""A world paced by its learner, as real processes over Zenoh: this test is the learner (its
liveliness token, its consumed messages). The world stops publishing where one more tick would
put it too far ahead, goes on when the learner takes a step, and ends with a one-line error and a
`lost` event when the learner's token goes away while it waits. Checked in simulation steps."""

from __future__ import annotations

import json

import pytest

from services import messages as msg
from tools.faults import Cluster, Observer

pytestmark = pytest.mark.slow
LEAD = 4


def _step(seen) -> int:
    return seen.clock[-1][1].step if seen.clock else -1


def _stays_at(obs, step: int, what: str) -> None:
    """The world reaches `step` and goes no further within a second."""
    obs.wait_for(lambda s: _step(s) >= step, 60, what)
    with pytest.raises(TimeoutError):
        obs.wait_for(lambda s: _step(s) > step, 1.0, "a step too far ahead")
    assert _step(obs.seen) == step


def test_a_paced_world_waits_for_the_learner_resumes_and_stops_when_it_is_gone(tmp_path):
    result = tmp_path / "world.json"
    with Cluster(tmp_path / "logs") as cluster, Observer(cluster.endpoint, cmds=False, states=False) as obs:
        token = obs.session.liveliness().declare_token(msg.alive_key("w0", "learner"))
        consumed = obs.session.declare_publisher(msg.consumed_key("w0"))
        for r in ("robot0", "robot1"):
            cluster.start(r, "agent", ["--robot", r, "--policy", "target"])
        cluster.start("world", "world", ["--scenario", "circle-2", "--max-steps", "300", "--wait-for", "learner",
                                         "--pace-by-learner", "--max-lead-steps", str(LEAD), "--result", str(result)])
        # nothing consumed yet (tick -1): ticks 0..3 go out, tick 4 would be 5 ahead
        _stays_at(obs, LEAD - 1, "the first ticks")

        def take(tick: int) -> None:
            consumed.put(msg.encode_consumed(msg.Consumed(msg.stamp_ns(tick, 0.1), tick, 0, "w0")))

        take(2)
        _stays_at(obs, 2 + LEAD, "the ticks the learner let out")
        take(5)
        _stays_at(obs, 5 + LEAD, "the next ones")
        token.undeclare()
        assert cluster.wait("world", 30) == 2, cluster.log("world")
        obs.wait_for(lambda s: any(e.kind == "lost" and e.detail.get("peer") == "learner" for _, e in s.events),
                     10, "the learner's loss as an event")
        log = cluster.log("world")
    out = json.loads(result.read_text())
    assert "the learner's liveliness token is gone" in out["error"], out
    assert out["pacing"]["lead_max"] == LEAD and out["pacing"]["paced_ticks"] >= 3, out["pacing"]
    line = next(ln for ln in log.splitlines() if ln.startswith("hnrn serve world: error:"))
    assert "world w0: the learner's liveliness token is gone" in line
