"""Faults with real processes over Zenoh on loopback: a killed agent, learner, world, recorder.

Each test starts a router and the services as separate interpreters (`tools.faults.Cluster`),
breaks one on purpose and checks behaviour from what the world publishes (`Observer`), in
simulation steps, never in wall-clock timings.
"""

from __future__ import annotations

import json
import signal
import time

import numpy as np
import pytest

from tests.reliability.procs import wait_no_tagged
from tools.faults import Cluster, Observer

pytestmark = pytest.mark.slow
AGENT = ["--policy", "target"]


def _agents(cluster: Cluster, n: int, extra=()) -> None:
    for i in range(n):
        cluster.start(f"robot{i}", "agent", ["--robot", f"robot{i}", *AGENT, *extra])


def _step(seen) -> int:
    return seen.clock[-1][1].step if seen.clock else -1


def _realtime_world_at_step_15(cluster, obs, tmp_path, max_steps: int) -> None:
    """The realtime random-4 world (seed 0) of the agent-fault tests, run to step 15."""
    cluster.start("world", "world", ["--scenario", "random-4", "--seed", "0", "--mode", "realtime",
                                     "--max-steps", str(max_steps), "--result", str(tmp_path / "world.json")])
    obs.wait_for(lambda s: _step(s) >= 15, 60, "step 15")


def test_killed_agent_is_stopped_marked_lost_and_rejoins(tmp_path):
    with Cluster(tmp_path) as cluster, Observer(cluster.endpoint) as obs:
        _agents(cluster, 4)
        _realtime_world_at_step_15(cluster, obs, tmp_path, 90)
        t_kill = time.monotonic()
        cluster.kill("robot1")
        obs.wait_for(lambda s: any(e.kind == "lost" and e.robot == "robot1" for _, e in s.events), 10, "robot1 lost")
        lost_step = next(e.step for _, e in obs.events("lost") if e.robot == "robot1")
        obs.wait_for(lambda s: _step(s) >= lost_step + 10, 20, "ten steps after the loss")
        cluster.start("robot1", "agent", ["--robot", "robot1", *AGENT])
        obs.wait_for(lambda s: any(e.kind == "joined" and e.robot == "robot1" and t > t_kill for t, e in s.events),
                     30, "robot1 rejoined")
        join_step = next(e.step for t, e in obs.events("joined") if e.robot == "robot1" and t > t_kill)
        assert cluster.wait("world", 60) == 0, cluster.log("world")
        time.sleep(0.3)
        with obs.lock:
            states = {r: {s.step: s for _, s in v if s.episode == 0} for r, v in obs.seen.states.items()}
            last_cmd = max(c.step for t, c in obs.seen.cmds["robot1"] if t < t_kill)
    # Stopped at once: at most the 0.3 s watchdog (3 steps) on its last command, then still.
    assert lost_step <= last_cmd + 4, (lost_step, last_cmd)
    r1 = states["robot1"]
    # the state of the loss step was published before the loss was seen, so from the next one on
    still = [r1[k] for k in range(lost_step + 1, join_step + 1) if k in r1]
    assert len(still) >= 8
    assert all(s.v_mps == 0.0 and s.w_rps == 0.0 and s.status == 3 for s in still), [(s.step, s.v_mps, s.status) for s in still]
    assert len({(s.x, s.y) for s in still}) == 1
    # ... while the others went on driving
    for r in ("robot0", "robot2", "robot3"):
        a, b = states[r][lost_step], states[r][lost_step + 8]
        assert a.status != 0 or np.hypot(b.x - a.x, b.y - a.y) > 0.2, r
    # ... and after the restart robot1 drives again under its new agent
    after = [r1[k] for k in sorted(r1) if k > join_step + 2]
    assert after and after[0].status == 0
    assert np.hypot(after[-1].x - still[-1].x, after[-1].y - still[-1].y) > 0.2
    result = json.loads((tmp_path / "world.json").read_text())
    assert result["episodes"][0]["steps"] >= 60


def _read_stream(path) -> tuple[dict, bool]:
    """{topic: [sequence...]} from an MCAP read record by record (the reader's recovery path:
    no summary needed), and whether the tail was torn."""
    from mcap.reader import NonSeekingReader

    topics: dict[str, list[int]] = {}
    torn = False
    with open(path, "rb") as f:
        it = NonSeekingReader(f, validate_crcs=True).iter_messages(log_time_order=False)
        while True:
            try:
                _, channel, message = next(it)
            except StopIteration:
                break
            except Exception:  # the torn end of a killed writer
                torn = True
                break
            topics.setdefault(channel.topic, []).append(message.sequence)
    return topics, torn


def test_recorder_sigkill_keeps_all_but_the_last_second_and_graceful_stop_keeps_all(tmp_path):
    from mcap.reader import make_reader

    killed, graceful = tmp_path / "killed.mcap", tmp_path / "graceful.mcap"
    with Cluster(tmp_path) as cluster, Observer(cluster.endpoint, cmds=False, states=False) as obs:
        cluster.start("rec-graceful", "recorder", ["--output", str(graceful), "--world", "wrec"])
        cluster.start("rec-killed", "recorder", ["--output", str(killed), "--world", "w0"])
        deadline = time.monotonic() + 30
        while "hnrn/wrec/recorder/alive" not in obs.live_tokens() and time.monotonic() < deadline:
            time.sleep(0.1)
        _agents(cluster, 4)
        cluster.start("world", "world", ["--scenario", "random-4", "--seed", "1", "--mode", "realtime",
                                         "--max-steps", "60", "--wait-for", "recorder"])
        obs.wait_for(lambda s: _step(s) >= 35, 60, "step 35")
        t_kill = time.monotonic()
        cluster.kill("rec-killed")
        assert cluster.wait("world", 60) == 0, cluster.log("world")
        time.sleep(0.5)
        assert cluster.stop("rec-graceful") == 0, cluster.log("rec-graceful")
        with obs.lock:
            clock = [(t, c.step) for t, c in obs.seen.clock if c.episode == 0]
    seen_steps = [k for _, k in clock]
    assert seen_steps == list(range(61))
    # graceful: a valid file with its summary, every clock tick and every state of every robot
    with open(graceful, "rb") as f:
        reader = make_reader(f)
        counts = {c.topic: 0 for c in reader.get_summary().channels.values()}
        for _, channel, message in reader.iter_messages():
            counts[channel.topic] += 1
    assert counts["hnrn/w0/clock"] == 61
    assert all(counts[f"hnrn/w0/robot{i}/state"] == 61 for i in range(4)), {k: v for k, v in counts.items() if "state" in k or "cmd" in k}
    # killed: readable record by record; holds every tick seen more than a second before the kill
    topics, torn = _read_stream(killed)
    recorded = sorted(set(topics.get("hnrn/w0/clock", [])))
    before = [k for t, k in clock if t < t_kill - 1.0]
    assert before, "the kill came too early to say anything"
    assert set(before) <= set(recorded), sorted(set(before) - set(recorded))
    assert recorded == list(range(len(recorded)))  # no hole in what was kept
    # the project's own recovery writes a valid file with the same clock ticks
    import subprocess
    import sys

    fixed = tmp_path / "fixed.mcap"
    p = subprocess.run([sys.executable, "-m", "tools.cli", "replay", str(killed), "--recover", "--output", str(fixed),
                        "--json"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr[-2000:]
    with open(fixed, "rb") as f:
        ticks = sorted({m.sequence for _, _, m in make_reader(f).iter_messages(topics=["hnrn/w0/clock"])})
    assert ticks == recorded


def _hnrn_weights(tmp_path):
    """A weights dir for agents: the shipped HMM and a freshly initialised actor of the learner's layout."""
    import shutil

    from hnrn_core.policies.hnrn import WEIGHTS_DIR
    from hnrn_core.policies.numpy_actor import ACTOR_BEAMS
    from hnrn_core.training.ddpg_loop import TrainConfig
    from hnrn_core.training.ddpg import DDPG

    d = tmp_path / "weights"
    d.mkdir()
    shutil.copy(WEIGHTS_DIR / "hmm.npz", d / "hmm.npz")
    np.savez(d / "actor.npz", **DDPG(ACTOR_BEAMS, 2, TrainConfig().ddpg, seed=0).actor_params())
    return d


def _versions(seen, after: float = -1.0, before: float = float("inf")) -> dict[str, list[int]]:
    return {r: [c.weight_version for t, c in v if after < t < before] for r, v in seen.cmds.items()}


def test_learner_killed_and_restarted_agents_keep_driving_versions_keep_rising(tmp_path):
    weights = _hnrn_weights(tmp_path)
    ckpt = tmp_path / "ckpt"
    opts = json.dumps({"weights_dir": str(weights), "exploration_noise": 0.1})
    with Cluster(tmp_path) as cluster, Observer(cluster.endpoint, states=False) as obs:
        for i in range(4):
            cluster.start(f"robot{i}", "agent", ["--robot", f"robot{i}", "--policy", "hnrn", "--policy-options", opts,
                                                  "--learn"])
        cluster.start("learner", "learner", ["--worlds", "w0", "--variant", "hnrn", "--checkpoint-dir", str(ckpt), "--publish-every", "0.5",
                                             "--learning-starts", "300"])
        cluster.start("world", "world", ["--scenario", "random-4", "--seed", "2", "--episodes", "0", "--max-steps", "150",
                                         "--wait-for", "learner"])
        obs.wait_for(lambda s: (ckpt / "learner.pt").exists() and len(s.actors) >= 2
                     and min(max(_versions(s)[r] or [0]) for r in ("robot0", "robot1", "robot2", "robot3")) >= 1,
                     150, "a checkpoint and agents running learned weights")
        with obs.lock:
            n_pub = len(obs.seen.actors)
        # killed between two checkpoints: versions were published after the last one
        obs.wait_for(lambda s: len(s.actors) >= n_pub + 3, 30, "three more weight publications")
        t_kill = time.monotonic()
        cluster.kill("learner")
        with obs.lock:
            published_before = max(v for _, v in obs.seen.actors)
            step_at_kill = len(obs.seen.clock)
        obs.wait_for(lambda s: len(s.clock) >= step_at_kill + 30, 60, "30 steps without a learner")
        time.sleep(max(0.0, t_kill + 3.0 - time.monotonic()))
        t_restart = time.monotonic()
        cluster.restart("learner")
        obs.wait_for(lambda s: any(t > t_restart for t, _ in s.actors), 90, "a weight publication by the new learner")
        obs.wait_for(lambda s: all(max(_versions(s, after=t_restart)[r] or [0]) > published_before
                                   for r in ("robot0", "robot1", "robot2", "robot3")), 60, "agents on the new learner's weights")
        with obs.lock:
            during = _versions(obs.seen, after=t_kill + 0.5, before=t_restart)
            after = [v for t, v in obs.seen.actors if t > t_restart]
            before = _versions(obs.seen, before=t_kill)
    assert "resumed" in cluster.log("learner", 200)
    for r, vs in during.items():
        # the weights they had (or the last publication, swapped in just after the kill), unchanged
        assert vs and len(set(vs)) == 1 and before[r][-1] <= vs[0] <= published_before, (r, vs[:3], before[r][-3:])
    assert min(after) > published_before, (min(after), published_before)


def test_world_killed_and_restarted_agents_wait_and_resume(tmp_path):
    from hnrn_core.policies.registry import make_policy
    from hnrn_core.rollout import run_scenario

    world_args = ["--scenario", "random-4", "--seed", "0", "--max-steps", "120"]
    with Cluster(tmp_path) as cluster, Observer(cluster.endpoint, states=False, cmds=False) as obs:
        _agents(cluster, 4)
        cluster.start("world", "world", [*world_args, "--result", str(tmp_path / "first.json")])
        obs.wait_for(lambda s: _step(s) >= 30, 60, "step 30")
        cluster.kill("world")
        time.sleep(1.0)
        assert all(cluster.alive(f"robot{i}") for i in range(4))
        cluster.start("world", "world", [*world_args, "--result", str(tmp_path / "second.json")])
        assert cluster.wait("world", 90) == 0, cluster.log("world")
        assert all(cluster.alive(f"robot{i}") for i in range(4))  # nobody restarted them
    assert not (tmp_path / "first.json").exists()
    second = json.loads((tmp_path / "second.json").read_text())
    assert second["deadline_misses"] == 0  # every agent answered every step of the new world
    reference = run_scenario("random-4", make_policy("target"), 0, max_steps=120).world.state.pose()
    np.testing.assert_allclose(np.array(second["episodes"][0]["final_pose"]), reference, atol=1e-9, rtol=0)


def test_frozen_agent_is_stopped_by_the_watchdog_and_drives_again_when_thawed(tmp_path):
    """SIGSTOP keeps the TCP link and the liveliness token: only the 0.3 s watchdog protects."""
    with Cluster(tmp_path) as cluster, Observer(cluster.endpoint) as obs:
        _agents(cluster, 4)
        _realtime_world_at_step_15(cluster, obs, tmp_path, 70)
        t_freeze = time.monotonic()
        cluster.kill("robot1", signal.SIGSTOP)
        obs.wait_for(lambda s: _step(s) >= 15 + 20, 30, "twenty frozen steps")
        t_thaw = time.monotonic()
        with obs.lock:
            step_thaw = _step(obs.seen)
        cluster.kill("robot1", signal.SIGCONT)
        assert cluster.wait("world", 60) == 0, cluster.log("world")
        time.sleep(0.3)
        with obs.lock:
            r1 = {s.step: s for _, s in obs.seen.states["robot1"] if s.episode == 0}
            # robot1 can send nothing between SIGSTOP and SIGCONT, so every command seen before
            # the thaw left before the freeze (one still in flight at t_freeze arrives after it)
            last_cmd = max(c.step for t, c in obs.seen.cmds["robot1"] if t < t_thaw)
        lost = [e for _, e in obs.events("lost") if e.robot == "robot1"]
    assert not lost  # still live: not marked lost, just held
    # at most the watchdog's 3 steps on its last command, then held until the thaw
    frozen = [r1[k] for k in range(last_cmd + 4, step_thaw + 1) if k in r1]
    assert len(frozen) >= 10, (last_cmd, step_thaw)
    assert all(s.v_mps == 0.0 and s.w_rps == 0.0 and s.status == 0 for s in frozen), \
        (last_cmd, [(s.step, s.v_mps, s.w_rps, s.status) for s in frozen if (s.v_mps, s.w_rps, s.status) != (0.0, 0.0, 0)])
    assert len({(s.x, s.y) for s in frozen}) == 1
    moved = [r1[k] for k in sorted(r1) if k > step_thaw + 5]
    assert moved and np.hypot(moved[-1].x - frozen[-1].x, moved[-1].y - frozen[-1].y) > 0.1
