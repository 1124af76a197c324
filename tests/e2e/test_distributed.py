"""Real processes over Zenoh on loopback: router, world, 5 agents, recorder (hnrn launch).

Asserts on the MCAP file read with the plain `mcap` reader (schemas decoded from the file
itself), on lockstep == in-process equality, and that no process survives the run.
"""

from __future__ import annotations

import os
from collections import defaultdict

import numpy as np
import pytest

from deploy.launch import LaunchConfig, launch

pytestmark = pytest.mark.slow

SCENARIO, SEED, STEPS = "random-5", 4, 150
"""Seed 4 (with the test's random memory actor): robots 0, 3 and 4 stall and detour (stall recovery)
within the 150 steps and clear approaches lower lambda_s, so the lockstep check covers the
policy's per-robot memory (scan history, hazard filter, stall state) and every addition."""


@pytest.fixture(scope="module")
def run(tmp_path_factory, hnrn_weights):
    tmp = tmp_path_factory.mktemp("e2e")
    cfg = LaunchConfig(scenario=SCENARIO, seed=SEED, max_steps=STEPS, record=str(tmp / "run.mcap"), progress=False,
                       policy="hnrn", policy_options={"weights_dir": str(hnrn_weights)}, log_dir=str(tmp / "logs"),
                       startup_timeout_s=60, extra_world_args=["--lockstep-timeout", "20"])
    res = launch(cfg)
    assert res.returncode == 0, res.log_dir
    return res


def read_mcap(path):
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    by_topic = defaultdict(list)
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            by_topic[channel.topic].append((message, decoded, schema.name))
    return by_topic


def test_every_robot_every_step_is_recorded(run):
    topics = read_mcap(run.record)
    world = run.worlds[0]
    steps = world["episodes"][0]["steps"]
    assert steps >= 1
    for i in range(5):
        for topic, n_expected, schema in (("scan", steps + 1, "foxglove.LaserScan"), ("pose", steps + 1, "foxglove.PoseInFrame"),
                                          ("state", steps + 1, "hnrn.v1.RobotState"), ("cmd_vel", steps, "hnrn.v1.CmdVel")):
            recs = topics[f"hnrn/w0/robot{i}/{topic}"]
            seqs = sorted(m.sequence for m, _, _ in recs)
            assert seqs == list(range(n_expected)), (i, topic)
            assert {s for _, _, s in recs} == {schema}
            # publish_time is the simulation time, log_time the wall clock of receipt.
            for m, decoded, _ in recs:
                assert m.publish_time == m.sequence * 100_000_000
                assert m.log_time > 1_600_000_000 * 10**9
        scans = topics[f"hnrn/w0/robot{i}/scan"]
        assert all(len(d.ranges) == 360 and d.timestamp.ToNanoseconds() == m.publish_time for m, d, _ in scans)
    scene_steps = sorted(m.sequence for m, _, _ in topics["hnrn/w0/scene"])
    assert scene_steps == sorted(set(range(0, steps + 1, 5)) | {steps})
    goal_steps = sorted(m.sequence for m, _, _ in topics["hnrn/w0/robot0/goal"])
    assert goal_steps == sorted(set(range(0, steps + 1, 10)) | {steps})
    kinds = [d.kind for _, d, _ in topics["hnrn/w0/events"]]
    assert kinds[0] == "episode_start" and kinds[-1] == "episode_end"


def test_lockstep_equals_in_process(run, hnrn_weights):
    from hnrn_core.policies.registry import make_policy
    from hnrn_core.rollout import run_episode
    from hnrn_core.scenarios import make_scenario
    from hnrn_core.world import World

    from tests.core.test_one_robot_path import Recording

    policy = make_policy("hnrn", weights_dir=str(hnrn_weights))
    policy.approach = Recording(policy.approach)
    ref = run_episode(World(make_scenario(SCENARIO, SEED)), policy, seed=SEED, max_steps=STEPS, record=True)
    assert policy.recovery.detours.sum() >= 1  # the agents' stall memory is part of what must agree
    assert policy.approach.engaged >= 1  # and so are the clear approaches the docstring above counts on
    poses, commands = ref.trajectory.arrays()
    topics = read_mcap(run.record)
    dist = np.zeros_like(poses)
    cmds = np.zeros_like(commands)
    for i in range(poses.shape[1]):
        for m, d, _ in topics[f"hnrn/w0/robot{i}/state"]:
            dist[m.sequence, i] = (d.x, d.y, d.yaw)
        for m, d, _ in topics[f"hnrn/w0/robot{i}/cmd_vel"]:
            cmds[m.sequence, i] = (d.v_mps, d.w_rps)
    ep = run.worlds[0]["episodes"][0]
    assert ep["steps"] == ref.metrics.steps
    assert np.max(np.abs(dist - poses)) <= 1e-9
    assert np.max(np.abs(cmds - commands)) <= 1e-9
    assert ep["metrics"]["collision_rate"] == ref.metrics.collision_rate
    assert ep["metrics"]["robot_success_rate"] == ref.metrics.robot_success_rate


def test_no_process_left_behind(run):
    assert len(run.pids) == 1 + 1 + 1 + 5  # router, recorder, world, agents
    alive = [p for p in run.pids if os.path.exists(f"/proc/{p}") and open(f"/proc/{p}/stat").read().split(")")[-1].split()[0] != "Z"]
    assert alive == []


def test_replay_verify_render_and_recover(run, tmp_path):
    from tools.replay import load, render, verify_episode

    rec = load(run.record)
    (v,) = [verify_episode(ep) for ep in rec.episodes.values()]
    assert v["verified"] and v["max_divergence"] == 0.0 and v["lockstep_agent_vs_applied"] == 0.0
    assert render(rec, str(tmp_path / "t.png")) and (tmp_path / "t.png").stat().st_size > 10_000
    data = open(run.record, "rb").read()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:-200])  # what a SIGKILLed writer leaves: no footer, a torn summary
    part = load(str(cut), recover=True)
    assert part.truncated and part.messages == rec.messages


def test_replay_republishes_every_message_with_its_sim_time(run):
    import subprocess
    import sys
    import threading
    import time

    from services import messages as msg
    from services.transport import ZenohConfig, free_port, open_session, wait_for_port
    from tools.replay import load, republish

    rec = load(run.record, keep_raw=True)
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    router = subprocess.Popen([sys.executable, "-m", "services.main", "router", "--listen", endpoint],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        assert wait_for_port("127.0.0.1", port, 10)
        got, lock = [], threading.Lock()

        def on(sample):
            with lock:
                got.append((str(sample.key_expr), msg.decode_attachment(sample.attachment.to_bytes())))

        with open_session(ZenohConfig(connect=[endpoint])) as s:
            sub = s.declare_subscriber("hnrn/**", on)
            sent = republish(rec, speed=20.0, endpoint=[endpoint], listen=[])
            deadline = time.monotonic() + 20
            while len(got) < sent and time.monotonic() < deadline:
                time.sleep(0.05)
            del sub
    finally:
        router.terminate()
        router.wait()
    assert sent == rec.messages and len(got) == sent
    states = [a for k, a in got if k == "hnrn/w0/robot0/state"]
    assert [a[1] for a in states] == list(range(len(states))) and all(a[0] == a[1] * 100_000_000 for a in states)


def _tampered_copy(src, dst, robot: str = "robot0", step: int = 10, dx: float = 0.01) -> None:
    """The recording with one robot's state at one step moved by `dx` (everything else as is)."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    from services import messages as msg

    with open(src, "rb") as f_in, open(dst, "wb") as f_out:
        reader = make_reader(f_in)
        summary = reader.get_summary()
        w = Writer(f_out)
        w.start()
        schemas = {sid: w.register_schema(s.name, s.encoding, s.data) for sid, s in summary.schemas.items()}
        channels = {cid: w.register_channel(c.topic, c.message_encoding, schemas.get(c.schema_id, 0), c.metadata)
                    for cid, c in summary.channels.items()}
        for _, channel, m in reader.iter_messages():
            data = m.data
            if channel.topic == f"hnrn/w0/{robot}/state":
                pb = msg.RobotStatePb()
                pb.ParseFromString(data)
                if pb.step == step:
                    pb.x += dx
                    data = pb.SerializeToString()
            w.add_message(channels[m.channel_id], m.log_time, data, m.publish_time, m.sequence)
        w.finish()


def test_replay_verify_of_a_tampered_recording_says_not_verified(run, tmp_path):
    import subprocess
    import sys

    ok = subprocess.run([sys.executable, "-m", "tools.cli", "replay", run.record, "--verify"], capture_output=True,
                        text=True, timeout=120)
    assert ok.returncode == 0 and "NOT verified" not in ok.stderr, ok.stderr
    bad = tmp_path / "tampered.mcap"
    _tampered_copy(run.record, bad)
    p = subprocess.run([sys.executable, "-m", "tools.cli", "replay", str(bad), "--verify"], capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 1, (p.stdout, p.stderr)
    lines = [line for line in p.stderr.splitlines() if "NOT verified" in line]
    assert len(lines) == 1 and "episode 0" in lines[0] and "step 10" in lines[0], p.stderr
