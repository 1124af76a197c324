"""The supervisor's restart rules: back-off, budget, give-up, and no process left behind."""

from __future__ import annotations

import time

import psutil

from deploy.supervisor import Death, RestartPolicy, Supervisor


def test_back_off_doubles_from_half_a_second_to_eight():
    p = RestartPolicy()
    assert [p.delay(k) for k in range(1, 8)] == [0.5, 1.0, 2.0, 4.0, 8.0, 8.0, 8.0]


def test_death_lines_name_the_process_and_how_it_ended():
    d = Death("agent", "w0-robot3", 1234, -9, 6.24, action="restart", delay_s=0.5, robot="robot3")
    assert d.line() == "agent w0-robot3 pid 1234 died at +6.2 s, killed by SIGKILL, restarted after 0.5 s"
    assert Death("learner", "learner", 7, 1, 2.0).line() == "learner learner pid 7 died at +2.0 s, exit code 1"


def test_a_child_dying_at_once_is_restarted_then_given_up(tmp_path):
    events = []
    policy = RestartPolicy(first_delay_s=0.05, max_delay_s=0.2, budget=2, window_s=60.0)
    sup = Supervisor(tmp_path, respawn=("agent",), policy=policy, on_event=lambda k, c, d: events.append(k),
                     env={"HNRN_TEST_AGENT_CRASH_AT_START": "robot0"})
    try:
        sup.spawn("agent", "robot0", ["agent", "--robot", "robot0", "--policy", "target"], robot="robot0")
        deadline = time.monotonic() + 60
        while not sup.children["robot0"].given_up and time.monotonic() < deadline:
            sup.poll()
            time.sleep(0.02)
        assert [d.action for d in sup.deaths] == ["restart", "restart", "given_up"]
        assert [d.delay_s for d in sup.deaths[:2]] == [0.05, 0.1] and all(d.returncode == 70 for d in sup.deaths)
        assert "gave up on robot0: it died 3 times in 60 s (restart budget 2)" in sup.deaths[-1].line()
        assert events == ["died", "restarted", "died", "restarted", "died"]
        assert len(sup.all_pids()) == 3 and sup.children["robot0"].starts == 3
        time.sleep(0.5)
        sup.poll()
        assert len(sup.deaths) == 3  # given up: never started again
    finally:
        sup.shutdown()
    assert not [p for p in sup.all_pids() if psutil.pid_exists(p) and psutil.Process(p).status() != psutil.STATUS_ZOMBIE]


def test_a_stopped_child_is_not_a_death_and_not_restarted(tmp_path):
    sup = Supervisor(tmp_path, respawn=("agent",), policy=RestartPolicy(first_delay_s=0.05))
    try:
        sup.spawn("agent", "robot0", ["agent", "--robot", "robot0", "--policy", "target", "--connect",
                                      "tcp/127.0.0.1:9"], robot="robot0")
        sup.stop_one("robot0", timeout_s=10)
        time.sleep(0.2)
        assert sup.poll() == [] and sup.deaths == [] and sup.children["robot0"].starts == 1
    finally:
        sup.shutdown()
