"""Thousands of bad messages at a live lockstep world and its agents change nothing.

Hypothesis draws malformed messages for every key the world and the agents subscribe to
(random and truncated bytes, another message type, wrong sizes, NaN/inf, huge values, unknown
robot ids, robot A's command on robot B's key, bad actor weights, floods); they are put on the
wire while the run goes on. Lockstep makes the episode exact, so every completed episode must
end with the same poses as the in-process run of the same seed; every message sent must be
counted as rejected, by the world or by each agent (but an oversize state, which the router drops
before an agent's low-latency link); nothing crashes; each kind is logged once.
"""

from __future__ import annotations

import ast
import json
import math
import re
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from services import messages as msg
from tools.faults import Cluster, Observer

pytestmark = pytest.mark.slow
N = 4
W = "w0"
ROBOTS = [msg.robot_name(i) for i in range(N)]


def _cmd(robot, v=0.1, w=0.0, step=0, episode=0, **kw):
    return msg.encode_cmd_vel(msg.CmdVel(0, step, episode, robot, v, w, 0, 0)) if not kw else \
        msg.CmdVelPb(stamp_ns=0, step=step, episode=episode, robot=robot, v_mps=v, w_rps=w,
                     schema_version=kw.get("schema_version", msg.SCHEMA_VERSION)).SerializeToString()


def _state(robot, x=0.0, step=0, episode=0, radius=0.2, status=0, ranges=None):
    m = msg.RobotStatePb(stamp_ns=0, step=step, episode=episode, robot=robot, x=x, y=0.0, yaw=0.0,
                         radius_m=radius, range_max_m=3.5, status=status, schema_version=msg.SCHEMA_VERSION)
    m.ranges.extend(np.full(360, 1.0) if ranges is None else ranges)
    return m.SerializeToString()


def _scan(robot, n_beams=360, value=1.0):
    return msg.encode_scan(0, robot, np.full(n_beams, value), 0.0, 0.0, 0.0)


def _actor(version, params, sha=None):
    raw = msg.ActorWeightsPb(version=version, sha256=sha or "", schema_version=msg.SCHEMA_VERSION)
    for name in sorted(params):
        a = np.ascontiguousarray(params[name], dtype="<f4")
        raw.tensors.add(name=name, shape=list(a.shape), dtype="float32", data=a.tobytes())
    return raw.SerializeToString()


robot = st.sampled_from(ROBOTS)
steps = st.integers(0, 2**31)
floats_bad = st.sampled_from([math.nan, math.inf, -math.inf])
att = st.one_of(st.none(), st.binary(max_size=20),
                st.builds(msg.encode_attachment, st.integers(0, 2**40), st.integers(0, 600), st.integers(0, 3)))


@st.composite
def world_bad(draw):
    """(key, payload) for the world's `hnrn/w0/*/cmd_vel` subscriber, and the expected kind."""
    r = draw(robot)
    key = msg.robot_key(W, r, "cmd_vel")
    kind = draw(st.sampled_from(["random", "truncated", "schema", "nonfinite", "huge", "unknown", "wrong_key", "version"]))
    if kind == "random":
        return key, draw(st.binary(min_size=1, max_size=300))
    if kind == "truncated":
        full = _cmd(r, step=draw(steps))
        return key, full[:draw(st.integers(1, len(full) - 1))]
    if kind == "schema":  # another message type on the command key
        return key, draw(st.sampled_from([_state(r), _scan(r, 8),
                                          msg.encode_clock(msg.Clock(0, 1, 0, "lockstep", 4, 4, False, 0))]))
    if kind == "nonfinite":
        bad = draw(floats_bad)
        return key, _cmd(r, v=bad if draw(st.booleans()) else 0.0, w=bad, step=draw(steps))
    if kind == "huge":
        return key, _cmd(r, v=draw(st.floats(1e3, 1e300)) * draw(st.sampled_from([1, -1])), step=draw(steps))
    if kind == "unknown":
        other = draw(st.sampled_from(["robot99", "robot4", "robot01", "robotX", "r0", "learner"]))
        return msg.robot_key(W, other, "cmd_vel"), _cmd(other, step=draw(steps))
    if kind == "wrong_key":
        other = draw(robot.filter(lambda o: o != r))
        return key, _cmd(other, step=draw(steps))
    return key, _cmd(r, step=draw(steps), schema_version=draw(st.integers(2, 99)))


@st.composite
def agent_bad(draw, actor_params):
    """(key, payload, attachment) for an agent's subscribers: its `state` (which carries the
    scan) and the actor weights."""
    r = draw(robot)
    if draw(st.integers(0, 9)) > 0:  # weights are megabytes: one message in ten
        key = msg.robot_key(W, r, "state")
        choice = draw(st.sampled_from(["random", "truncated", "nan", "wrong_key", "radius", "status", "schema",
                                       "beams", "nan_ranges", "negative", "far", "version"]))
        payload = {
            "random": lambda: draw(st.binary(min_size=1, max_size=300)),
            "truncated": lambda: (lambda full: full[:draw(st.integers(1, len(full) - 1))])(_state(r, step=draw(steps))),
            "nan": lambda: _state(r, x=draw(floats_bad)),
            "wrong_key": lambda: _state(draw(robot.filter(lambda o: o != r))),
            "radius": lambda: _state(r, radius=-1.0),
            "status": lambda: _state(r, status=draw(st.integers(4, 2**31))),
            "schema": lambda: draw(st.sampled_from([_cmd(r), _scan(r), msg.encode_event(msg.Event(0, 0, 0, "lost", r))])),
            "beams": lambda: _state(r, ranges=np.ones(draw(st.integers(0, 720).filter(lambda b: b != 360)))),
            "nan_ranges": lambda: _state(r, ranges=np.full(360, draw(floats_bad))),
            "negative": lambda: _state(r, ranges=np.full(360, -1.0)),
            "far": lambda: _state(r, ranges=np.full(360, draw(st.floats(1e7, 1e300)))),
            "version": lambda: msg.RobotStatePb(robot=r, radius_m=0.2, range_max_m=3.5, ranges=[1.0] * 360,
                                                schema_version=draw(st.integers(2, 99))).SerializeToString(),
        }[choice]()
        return key, payload, draw(att)
    key = msg.actor_key(W)
    choice = draw(st.sampled_from(["random", "hash", "layout", "nan"]))
    from services.weights_verify import params_sha256

    if choice == "random":
        return key, draw(st.binary(min_size=1, max_size=300)), None
    if choice == "hash":  # right layout, wrong digest
        return key, _actor(draw(st.integers(10**6, 10**9)), actor_params, "0" * 64), None
    if choice == "layout":
        bad = {k: v[:-1] if v.ndim == 1 else v for k, v in actor_params.items()}
        return key, _actor(draw(st.integers(10**6, 10**9)), bad, params_sha256(bad)), None
    nan = dict(actor_params, b0=np.full_like(actor_params["b0"], np.nan))
    return key, _actor(draw(st.integers(10**6, 10**9)), nan, params_sha256(nan)), None


def _agent_rejections(log: str) -> dict:
    m = re.search(r"rejected input (\{.*\})", log)
    return ast.literal_eval(m.group(1)) if m else {}


def test_fuzzing_a_live_lockstep_run_changes_no_motion(tmp_path):
    from hnrn_core.policies.registry import make_policy
    from hnrn_core.rollout import run_scenario

    from tests.reliability.test_faults import _hnrn_weights

    weights = _hnrn_weights(tmp_path)
    with np.load(weights / "actor.npz") as d:
        actor_params = {k: d[k] for k in d.files}
    opts = json.dumps({"weights_dir": str(weights)})
    sent_world = 0
    sent_agents = 0  # counted once per agent that subscribes to the key
    with Cluster(tmp_path) as cluster, Observer(cluster.endpoint, states=False) as obs:
        for r in ROBOTS:
            cluster.start(r, "agent", ["--robot", r, "--policy", "hnrn", "--policy-options", opts])
        cluster.start("world", "world", ["--scenario", "random-4", "--seed", "0", "--episodes", "0", "--max-steps", "150",
                                         "--result", str(tmp_path / "world.json")])
        obs.wait_for(lambda s: len(s.clock) > 5, 60, "the run to start")
        import zenoh

        def put(key, payload, attachment=None):  # BLOCK: none of them may be lost on the way
            obs.session.put(key, payload, attachment=attachment, congestion_control=zenoh.CongestionControl.BLOCK)

        @settings(max_examples=1500, deadline=None, database=None, suppress_health_check=list(HealthCheck))
        @given(st.data())
        def send(data):
            nonlocal sent_world, sent_agents
            if data.draw(st.booleans()):
                key, payload = data.draw(world_bad())
                repeat = data.draw(st.sampled_from([1] * 20 + [200]))  # now and then a flood
                for _ in range(repeat):
                    put(key, payload)
                sent_world += repeat
            else:
                key, payload, attachment = data.draw(agent_bad(actor_params))
                put(key, payload, attachment=attachment)
                sent_agents += N if key.endswith("/actor") else 1

        send()
        oversize = b"\0" * (msg.MAX_PAYLOAD_BYTES + 1)
        put(msg.robot_key(W, "robot0", "cmd_vel"), oversize)
        put(msg.robot_key(W, "robot1", "state"), oversize)
        sent_world += 1
        # The oversize state is not counted by robot1: the router drops states over
        # LOWLATENCY_STATE_LIMIT before an agent's low-latency link, which cannot carry them (the
        # motion check below fails if it reached the link: the agent loses the states that follow).
        # The router delivers in order on each link: once every agent has answered a step published
        # after the last bad message, every bad message has been handled.
        with obs.lock:
            after = obs.seen.clock[-1][1]
        mark = (after.episode, after.step + 5)
        obs.wait_for(lambda s: all(any((c.episode, c.step) >= mark for _, c in s.cmds.get(r, [])[-20:]) for r in ROBOTS),
                     120, "every agent to answer after the last bad message")
        t_sent = time.monotonic()
        # the episode under fire runs to its end (all its steps were exposed to the fuzz)
        obs.wait_for(lambda s: any(e.kind == "episode_end" and t > t_sent for t, e in s.events), 120, "an episode end")
        episodes_done = len(obs.events("episode_end"))
        assert cluster.alive("world") and all(cluster.alive(r) for r in ROBOTS), "a service died under fuzzing"
        assert cluster.stop("world") == 0, cluster.log("world")
        for r in ROBOTS:
            assert cluster.stop(r) == 0, cluster.log(r)
        logs = {name: cluster.log(name, 400) for name in ["world", *ROBOTS]}
        reports = [e.detail for _, e in obs.events("rejected")]
        with obs.lock:
            diagnostics = {r: [d for _, d in obs.seen.diagnostics.get(r, [])] for r in ROBOTS}
    result = json.loads((tmp_path / "world.json").read_text())
    complete = [e for e in result["episodes"][:episodes_done]]
    assert len(complete) >= 1
    for ep in complete:
        ref = run_scenario("random-4", make_policy("hnrn", weights_dir=str(weights)), ep["seed"], max_steps=150)
        assert ep["steps"] == ref.world.state.step
        np.testing.assert_allclose(np.array(ep["final_pose"]), ref.world.state.pose(), atol=1e-9, rtol=0)
    assert result["deadline_misses"] == 0
    assert sum(result["rejected"].values()) == sent_world, (result["rejected"], sent_world)
    agent_counts = [_agent_rejections(logs[r]) for r in ROBOTS]
    assert sum(sum(c.values()) for c in agent_counts) == sent_agents, (agent_counts, sent_agents)
    # each agent reported its counts per kind on its diagnostics key as they came, ending with
    # exactly what it logged at exit, never decreasing on the way
    for r, counts in zip(ROBOTS, agent_counts):
        if not counts:
            continue
        seen = diagnostics[r]
        assert seen, f"{r} rejected {counts} but published no diagnostics"
        assert seen[-1].rejected == counts, (r, seen[-1].rejected, counts)
        assert all(a.rejected_total <= b.rejected_total for a, b in zip(seen, seen[1:])), r
        assert len(seen) >= 2  # not only the final report: one while the fuzz went on
    # reported as it happened on the diagnostics channel (`rejected` events), never more than counted
    assert reports and 0 < reports[-1]["rejected_total"] <= sent_world
    assert all(a["rejected_total"] <= b["rejected_total"] for a, b in zip(reports, reports[1:]))
    for kind in result["rejected"]:
        assert len(re.findall(rf"rejected {kind} on", logs["world"])) == 1, kind
