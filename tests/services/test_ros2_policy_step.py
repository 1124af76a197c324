"""The bench's `rclpy_policy` node computes per scan what `hnrn drive --step-on scan` computes
with its agent process: for the same scans and odometry, the same commands bit for bit. The
drive's side here is its own code (the bridge's callbacks, the state on the wire, the agent's
step), with Zenoh and ROS replaced by what records their messages."""

from __future__ import annotations

import struct
import threading

import numpy as np

from hnrn_core.policies.registry import make_policy
from services import messages as msg
from services import ros2_cdr as cdr
from services.agent import Agent, AgentConfig
from services.ros2_drive import AGENT_ROBOT, WORLD, DriveBridge, DriveConfig
from tools.bench_ros2_policy import PolicyStep

GOAL = (4.0, 1.5)


class _Put:
    def __init__(self):
        self.sent: list[bytes] = []

    def put(self, payload, attachment=None):
        self.sent.append(payload)

    publish = put


class _Offline(Agent):
    """The drive's agent without a Zenoh session: its commands are recorded."""

    def _declare(self) -> None:
        self.cmd_pub = _Put()
        self.exp_pub = None


class _Sample:
    def __init__(self, payload: bytes):
        self.payload, self._bytes = self, payload

    def to_bytes(self) -> bytes:
        return self._bytes


def _bridge() -> DriveBridge:
    """The drive's bridge as `_run` leaves it once driving, its publishers recording."""
    b = DriveBridge.__new__(DriveBridge)
    b.cfg = DriveConfig(robot="bench", goal=GOAL, step_on="scan")
    b._lock, b._step_event = threading.Lock(), threading.Event()
    b.halts, b.scan, b.odom, b.goal = set(), None, None, GOAL
    b.episode = b.step = b.scans = b.commands = 0
    b.compute_us, b.agent_rtt_ns, b._sent_ns, b._scan_stamps = [], [], {}, {}
    b.stepping, b.last_cmd_at = True, None
    b.state_pub, b.cmd_pub = _Put(), _Put()
    b.cmd_type, b._cmd_frame = "TwistStamped", "bench/base_footprint"
    return b


def _twist_stamped(data: bytes) -> tuple[int, float, float]:
    sec, nsec = struct.unpack_from("<iI", data, 4)
    v, *_, w = struct.unpack_from("<6d", data, len(data) - 48)
    return sec * 1_000_000_000 + nsec, v, w


def test_the_policy_node_commands_are_the_drive_bridge_and_agent_commands(monkeypatch):
    import time

    clock = [100.0]
    monkeypatch.setattr(time, "monotonic", lambda: clock[0])  # the bridge's callbacks read it
    bridge = _bridge()
    agent = _Offline(AgentConfig(world=WORLD, robot=AGENT_ROBOT), None, threading.Event(), make_policy("hnrn"))
    node = PolicyStep(GOAL)
    rng = np.random.default_rng(3)
    x = y = yaw = 0.0
    got_drive, got_node = [], []
    for k in range(40):
        v, w = 0.2, float(rng.uniform(-1.0, 1.0))
        x, y, yaw = x + 0.02 * np.cos(yaw), y + 0.02 * np.sin(yaw), yaw + 0.1 * w
        odom = cdr.odometry(k * 10**8, "bench", x, y, yaw, v, w)
        ranges = rng.uniform(0.3, 3.5, 360)
        ranges[rng.integers(0, 360, 20)] = np.inf  # no return, as REP 117 says it
        scan = cdr.laser_scan(10**9 + k * 10**8, "bench", ranges, 0.12, 3.5)
        clock[0] += 0.03
        bridge._on_odom(odom)
        node.on_odom(odom, clock[0])
        clock[0] += 0.04  # the scan comes later than the odometry: both advance the pose alike
        bridge._on_scan(scan)
        state = msg.decode_state(bridge.state_pub.sent[-1], msg.robot_key(WORLD, AGENT_ROBOT, "state"),
                                 robot=AGENT_ROBOT, n_beams=360)
        agent._act(state)
        bridge._on_cmd(_Sample(agent.cmd_pub.sent[-1]))
        got_drive.append(_twist_stamped(bridge.cmd_pub.sent[-1]))
        got_node.append(node.on_scan(scan, clock[0]))
    assert len(bridge.cmd_pub.sent) == 40 and bridge.commands == 40
    assert got_node == got_drive  # stamps, v and w: exact floats
    assert len({c[2] for c in got_node}) > 10  # the policy turned: the comparison saw commands that differ
    assert len(node.policy_ns) == 40


def test_no_command_before_odometry():
    node = PolicyStep(GOAL)
    assert node.on_scan(cdr.laser_scan(10**9, "bench", np.full(360, 2.0), 0.12, 3.5), 1.0) is None
    assert node.step == 0
