"""`hnrn drive --ros2` against the stand-in TurtleBot3 (tests/ros2/standin_tb3.py): the fleet's
agent process (the HNRN policy, as `hnrn launch` runs it) brings the robot to its goal round an obstacle from 5 Hz LDS-01 scans, and the
robot gets zero velocity when the agent is SIGKILLed, when its scan goes stale and on SIGTERM."""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from tests.ros2.rosenv import RosTestNode, new_domain_id, ros_env, wait_until
from tests.ros2.standin_tb3 import StandInTurtleBot3

ROOT = Path(__file__).resolve().parents[2]


class Drive:
    """`hnrn drive --ros2 ...` in a child process; its stderr read as it comes."""

    def __init__(self, domain: int, *args: str):
        self.proc = subprocess.Popen([sys.executable, "-m", "tools.cli", "drive", "--ros2", "--json", *args],
                                     env=ros_env(domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                     cwd=ROOT)
        self.err: list[str] = []
        self._reader = threading.Thread(target=lambda: self.err.extend(iter(self.proc.stderr.readline, "")), daemon=True)
        self._reader.start()

    def agent_pid(self) -> int:
        line = wait_until(lambda: next((x for x in self.err if "agent pid" in x), None), 30.0, "the agent's pid")
        return int(re.search(r"agent pid (\d+)", line).group(1))

    def finish(self, timeout: float = 60.0) -> tuple[int, dict]:
        # wait, then read stdout (one JSON line, far under a pipe's buffer): communicate() would
        # also read stderr, taking lines from the reader thread and closing the file under it
        try:
            self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            raise
        finally:
            self._reader.join(timeout=5)
        with self.proc.stdout, self.proc.stderr:
            out = self.proc.stdout.read()
        lines = [x for x in out.splitlines() if x.startswith("{")]
        assert lines, "".join(self.err)[-3000:]
        return self.proc.returncode, json.loads(lines[-1])


def _moving(bot) -> bool:
    return any(abs(v) > 0.05 for _, v, _ in bot.commands)


def _zero_after(bot, t: float):
    """The arrival time of the first zero command after monotonic time t, or None."""
    return next((at for at, v, w in bot.commands if at >= t and v == 0.0 and w == 0.0), None)


@pytest.mark.slow
def test_drive_brings_the_turtlebot_to_its_goal_round_an_obstacle_from_5_hz_scans():
    domain = new_domain_id()
    with RosTestNode("standin", domain) as t:
        bot = StandInTurtleBot3(t.node, "tb3", "TwistStamped")  # an obstacle sits on the straight line
        # typically 15-40 s: the policy, trained at 1 m/s, slows and detours at the obstacle
        drive = Drive(domain, "--robot", "tb3", "--goal", "1.6", "0", "--timeout", "100")
        rc, res = drive.finish(130)
        x, y, _ = bot.pose()
        commands = list(bot.commands)
    assert rc == 0 and res["result"] == "arrived", "".join(drive.err)[-3000:]
    assert res["cmd_vel_type"] == "TwistStamped"
    assert not bot.collided
    assert math.dist((x, y), (1.6, 0.0)) < 0.3 + 0.03  # the robot's own pose, not the bridge's idea of it
    # it went round the obstacle on the straight line ((0.8, 0.1), radius 0.15; the robot's 0.105):
    # where it passed it, it was off the line by more than the obstacle reaches into it
    beside = [abs(y) for x, y in bot.track if 0.6 <= x <= 1.0]
    assert beside and max(beside) > 0.15
    # the policy ran at 10 Hz on 5 Hz scans: about two steps per scan while driving, a command for each step
    assert 1.6 < res["steps"] / res["scans"] < 2.4, res
    assert res["commands"] >= 0.9 * res["steps"]
    assert max(abs(v) for _, v, _ in commands) <= 0.22 + 1e-9 and max(abs(w) for _, _, w in commands) <= 2.84 + 1e-9
    assert commands[-1][1:] == (0.0, 0.0)  # stopped on arrival
    # the drive stopped its agent and reaped it: a clean exit, no process left behind
    assert res["agent_exit_code"] == 0, open(res["agent_log"]).read()[-2000:]
    assert not Path(f"/proc/{res['agent_pid']}").exists()


@pytest.mark.slow
def test_a_sigkilled_agent_stops_the_robot_within_half_a_second_twist_and_goal_pose():
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    domain = new_domain_id()
    with RosTestNode("standin", domain) as t:
        bot = StandInTurtleBot3(t.node, "tb3", "Twist")  # Humble's cmd_vel type, found from the subscription
        goal_pub = t.node.create_publisher(PoseStamped, "/tb3/goal_pose", QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE))
        drive = Drive(domain, "--robot", "tb3", "--timeout", "60")  # the goal comes from /tb3/goal_pose
        pid = drive.agent_pid()

        def send_goal():
            g = PoseStamped()
            g.header.frame_id = "tb3/odom"
            g.pose.position.x, g.pose.position.y, g.pose.orientation.w = -1.5, -0.2, 1.0
            goal_pub.publish(g)
            return _moving(bot)

        wait_until(send_goal, 30.0, "the robot to drive to the goal pose", poll_s=0.3)
        os.kill(pid, signal.SIGKILL)
        killed = time.monotonic()
        stopped = wait_until(lambda: _zero_after(bot, killed), 2.0, "a zero command after the SIGKILL")
        rc, res = drive.finish(30)
        after = [(v, w) for at, v, w in bot.commands if at > stopped]
    assert stopped - killed < 0.5
    assert all(c == (0.0, 0.0) for c in after)  # nothing but zeros once stopped
    assert rc == 3 and res["result"] == "agent_died" and res["cmd_vel_type"] == "Twist"
    assert res["agent_exit_code"] == -signal.SIGKILL  # the drive reaped the agent it lost
    assert res["goal"] == [-1.5, -0.2]


@pytest.mark.slow
@pytest.mark.parametrize("step_on", ["timer", "scan"])
def test_a_stale_scan_and_sigterm_stop_the_robot(step_on):
    domain = new_domain_id()
    with RosTestNode("standin", domain) as t:
        bot = StandInTurtleBot3(t.node, "tb3", "TwistStamped")
        drive = Drive(domain, "--robot", "tb3", "--goal", "-1.5", "-0.3", "--timeout", "60", "--step-on", step_on)
        wait_until(lambda: _moving(bot), 30.0, "the robot to drive")
        bot.timers[2].cancel()  # the laser goes silent
        silent = time.monotonic()
        stale = wait_until(lambda: _zero_after(bot, silent + 0.2), 3.0, "a zero command once the scan is stale")
        # the laser stays silent until the drive calls the scan stale (the command timeout's zero,
        # at 0.3 s, may come first)
        wait_until(lambda: any("stale" in x for x in drive.err), 3.0, "the drive to report the stale scan")
        restarted = time.monotonic()
        bot.timers[2].reset()
        wait_until(lambda: any(at > restarted and abs(v) > 0.05 for at, v, _ in bot.commands), 5.0,
                   "driving again once the scan is back")
        drive.proc.send_signal(signal.SIGTERM)
        termed = time.monotonic()
        stopped = wait_until(lambda: _zero_after(bot, termed), 2.0, "a zero command after SIGTERM")
        rc, res = drive.finish(30)
    assert stale - silent < 0.5 + 0.2 + 0.15  # 0.5 s stale, the last scan up to 0.2 s old, a 10 Hz check
    assert stopped - termed < 0.5
    assert rc == 130 and res["result"] == "interrupted" and res["stale_stops"] >= 1
    assert res["agent_exit_code"] == 0  # the drive's SIGTERM reached its agent, in a session of its own
    assert bot.commands[-1][1:] == (0.0, 0.0)
    if step_on == "scan":
        assert 0 < res["steps"] <= res["scans"]  # one step per scan at most (none while halted)
