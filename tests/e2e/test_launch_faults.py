"""`hnrn launch` with a process killed under it: one robot's failure never stops the fleet.

Each test runs the real launcher (`python -m tools.cli launch ...`, a child of this test), finds
its router's endpoint from the router's command line (psutil), watches the run with the fleet
observer, SIGKILLs one of the launcher's children when the run is under way and checks what
the user sees (the summary, the exit code), what the recording holds, and that no process of
the run is left.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import psutil
import pytest

from deploy.launch import EXIT_COMPLETED_WITH_FAILURES
from deploy.observer import FleetObserver
from services import messages as msg
from tests.reliability.procs import kill_tagged, new_tag, tagged_env, wait_no_tagged

pytestmark = pytest.mark.slow
BASE = ["--scenario", "random-4", "--policy", "target", "--mode", "realtime", "--no-progress"]


class Run:
    """One `hnrn launch` and the observer of its fleet."""

    def __init__(self, tmp_path, *args: str, env: dict | None = None):
        self.tag = new_tag()
        self.record = tmp_path / "run.mcap"
        argv = [sys.executable, "-m", "tools.cli", "launch", *BASE, "--record", str(self.record),
                "--log-dir", str(tmp_path / "logs"), *args]
        self.proc = subprocess.Popen(argv, env=tagged_env(self.tag, **(env or {})), stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, start_new_session=True)
        self.obs = FleetObserver(self._endpoint(), ["w0"], clock=True, events=True, states=True)
        self.pids: set[int] = set()

    def _endpoint(self, timeout_s: float = 60.0) -> str:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for p in self.children():
                cmd = p.cmdline()
                if "router" in cmd and "--listen" in cmd:
                    return cmd[cmd.index("--listen") + 1]
            time.sleep(0.05)
        raise AssertionError("the launcher started no router")

    def children(self) -> list[psutil.Process]:
        try:
            return psutil.Process(self.proc.pid).children()
        except psutil.Error:
            return []

    def child(self, role: str, *words: str) -> psutil.Process:
        """The launcher's live child of this role (`python -m services.main ROLE ...`) whose command
        line holds every word (e.g. "robot1")."""
        for p in self.children():
            try:
                cmd = p.cmdline()
            except psutil.Error:
                continue
            if cmd[2:4] == ["services.main", role] and all(w in cmd for w in words):
                return p
        raise AssertionError(f"no {role} child running {words}")

    def kill(self, role: str, *words: str) -> int:
        p = self.child(role, *words)
        self.pids |= {c.pid for c in self.children()}
        p.send_signal(signal.SIGKILL)
        return p.pid

    def step(self) -> int:
        with self.obs.lock:
            return self.obs.seen.clock[-1][1].step if self.obs.seen.clock else -1

    def wait_step(self, k: int, timeout_s: float = 60.0) -> None:
        self.obs.wait_for(lambda s: s.clock and s.clock[-1][1].step >= k, timeout_s, f"step {k}")

    def finish(self, timeout_s: float = 120.0) -> tuple[int, str]:
        out, _ = self.proc.communicate(timeout=timeout_s)
        return self.proc.returncode, out.decode(errors="replace")

    def close(self) -> None:
        self.obs.close()
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.communicate()
        kill_tagged(self.tag)


@pytest.fixture
def run_factory(tmp_path):
    runs = []

    def make(*args, **kw):
        runs.append(Run(tmp_path, *args, **kw))
        return runs[-1]

    yield make
    for r in runs:
        r.close()


def _events(path, kinds=None) -> list:
    """The events in a recording, read record by record (a SIGKILLed recorder's file has a torn tail)."""
    from mcap.reader import NonSeekingReader

    out = []
    with open(path, "rb") as f:
        it = NonSeekingReader(f).iter_messages(topics=["hnrn/w0/events"], log_time_order=False)
        while True:
            try:
                _, ch, m = next(it)
            except StopIteration:
                break
            except Exception:  # the torn tail
                break
            e = msg.decode_event(m.data, ch.topic)
            if kinds is None or e.kind in kinds:
                out.append(e)
    return out


def _no_orphans(run: Run) -> None:
    assert wait_no_tagged(run.tag, timeout=20.0) == []
    assert not [p for p in run.pids if psutil.pid_exists(p) and psutil.Process(p).status() != psutil.STATUS_ZOMBIE]


def _states(run: Run, robot: str) -> dict:
    with run.obs.lock:
        return {s.step: s for _, s in run.obs.seen.states.get(robot, []) if s.episode == 0}


def test_dead_agent_without_respawn_its_robot_holds_the_others_arrive(run_factory):
    run = run_factory("--max-steps", "150")
    run.wait_step(15)
    pid = run.kill("agent", "robot1")
    run.obs.wait_for(lambda s: any(e.kind == "lost" and e.robot == "robot1" for _, e in s.events), 10, "robot1 lost")
    rc, out = run.finish()
    assert rc == EXIT_COMPLETED_WITH_FAILURES, out
    assert f"agent w0-robot1 pid {pid} died at +" in out and "killed by SIGKILL" in out, out
    assert "completed with failures" in out and "lost=1" in out, out
    lost_step = next(e.step for _, e in run.obs.events("lost") if e.robot == "robot1")
    r1 = _states(run, "robot1")
    held = [r1[k] for k in sorted(r1) if k > lost_step]
    assert len(held) >= 10 and all(s.status == msg.STATUS_LOST and s.v_mps == 0.0 for s in held)
    assert len({(s.x, s.y) for s in held}) == 1
    for r in ("robot0", "robot2", "robot3"):  # the others drove on to their targets
        last = _states(run, r)
        assert last[max(last)].status == msg.STATUS_ARRIVED, (r, last[max(last)].status)
    ends = _events(run.record, {"episode_end", "process_died"})
    assert [e.kind for e in ends] == ["process_died", "episode_end"]
    assert ends[0].robot == "robot1" and ends[0].detail["how"] == "killed by SIGKILL"
    _no_orphans(run)


def test_dead_agent_with_respawn_rejoins_and_drives_again(run_factory):
    run = run_factory("--max-steps", "200", "--respawn")
    run.wait_step(15)
    t_kill = time.monotonic()
    run.kill("agent", "robot1")
    run.obs.wait_for(lambda s: any(e.kind == "joined" and e.robot == "robot1" and t > t_kill for t, e in s.events),
                     30, "robot1 rejoined")
    join_step = next(e.step for t, e in run.obs.events("joined") if e.robot == "robot1" and t > t_kill)
    rc, out = run.finish()
    assert rc == EXIT_COMPLETED_WITH_FAILURES, out
    assert "agent w0-robot1" in out and "restarted after 0.5 s" in out, out
    r1 = _states(run, "robot1")
    lost_step = next(e.step for _, e in run.obs.events("lost") if e.robot == "robot1")
    held, after = r1[lost_step + 1], [r1[k] for k in sorted(r1) if k > join_step + 2]
    assert after and any(s.status in (msg.STATUS_ACTIVE, msg.STATUS_ARRIVED) for s in after)
    assert max(abs(s.x - held.x) + abs(s.y - held.y) for s in after) > 0.2  # it drove again
    kinds = [e.kind for e in _events(run.record, {"process_died", "restarted", "joined"}) if e.robot == "robot1"]
    assert kinds[-3:] == ["process_died", "restarted", "joined"], kinds
    _no_orphans(run)


def test_dead_learner_and_recorder_with_respawn_are_restarted(run_factory, tmp_path):
    run = run_factory("--learn", "--episodes", "0", "--duration", "45", "--respawn")
    run.wait_step(10, timeout_s=120)
    learner = run.kill("learner")
    run.obs.wait_for(lambda s: any(e.kind == "restarted" and e.detail.get("role") == "learner" for _, e in s.events),
                     30, "the learner restarted")
    run.obs.wait_for(lambda s: ("w0", "learner") in s.live, 60, "the new learner's token")
    recorder = run.kill("recorder")
    run.obs.wait_for(lambda s: any(e.kind == "restarted" and e.detail.get("role") == "recorder" for _, e in s.events),
                     30, "the recorder restarted")
    k = run.step()
    run.wait_step(k + 20)  # the run went on under the new recorder
    rc, out = run.finish()
    assert rc == EXIT_COMPLETED_WITH_FAILURES, out
    assert f"learner learner pid {learner} died" in out and f"recorder recorder pid {recorder} died" in out, out
    second = tmp_path / "run.1.mcap"
    assert second.exists() and f"recording: {run.record}, {second}" in out, out
    # the new recorder's file is complete and holds its own restart and the run after it
    kinds = [(e.kind, e.detail.get("role")) for e in _events(second, {"restarted", "process_died"})]
    assert ("process_died", "recorder") in kinds and ("restarted", "recorder") in kinds, kinds
    # the learner's restart is in the first file
    assert ("restarted", "learner") in [(e.kind, e.detail.get("role")) for e in _events(run.record, {"restarted"})]
    _no_orphans(run)


def test_agent_crashing_at_start_is_given_up_and_the_fleet_goes_on(run_factory):
    run = run_factory("--max-steps", "120", "--respawn", "--restart-budget", "2", "--startup-timeout", "8",
                      env={"HNRN_TEST_AGENT_CRASH_AT_START": "robot1"})
    rc, out = run.finish(timeout_s=150)
    assert rc == EXIT_COMPLETED_WITH_FAILURES, out
    said = [line for line in out.splitlines() if line.startswith("hnrn launch: ") and "w0-robot1" in line]
    assert len(said) == 3 and all("exit code 70" in line for line in said), out  # two restarts, then given up
    assert "restarted after 0.5 s" in said[0] and "restarted after 1 s" in said[1], said
    assert "gave up on w0-robot1: it died 3 times in 60 s (restart budget 2)" in said[2], said
    assert "lost=1" in out, out
    for r in ("robot0", "robot2", "robot3"):
        s = _states(run, r)
        assert s and s[max(s)].status == msg.STATUS_ARRIVED, r
    assert "gave_up" in [e.kind for e in _events(run.record)]
    _no_orphans(run)
