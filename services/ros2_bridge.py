"""The fleet in ROS 2: `hnrn serve ros2-bridge` (started by `hnrn launch --ros2`).

One process with a Zenoh client session and one rclpy node. For every robot of one world it
turns each step's `state` into `/<robot>/scan`, `/<robot>/odom`, `/<robot>/goal_pose` and the
robot's transforms on `/tf` (where tf2_msgs is installed), each agent's `cmd_vel` into
`/<robot>/cmd_vel` (TwistStamped), and the world's `clock` into `/clock`; topics, frames and QoS
are those of `services/ros2_msgs.py` and `services/ros2_node.py`. Every header carries the
simulation time, which `/clock` also gives, so `use_sim_time` nodes (RViz, Nav2) follow the run.

Messages go out from the Zenoh callbacks (no hand-over to another thread: faster, and nothing to
queue), as CDR bytes written by `services/ros2_cdr.py` (building rclpy message objects cost
more than everything else the bridge does). Publishers are created for a robot when its first state arrives. A liveliness token
`hnrn/<world>/ros2-bridge/alive` is declared once the subscriptions are in place, so a world
started with `--wait-for ros2-bridge` loses no step. Nothing goes from ROS 2 into the fleet.
"""

from __future__ import annotations

import json
import sys
import threading
import time
from dataclasses import dataclass, field

from hnrn_core.errors import UserError
from services import messages as msg
from services import ros2_cdr as cdr
from services import ros2_msgs as rm
from services.ros2_convert import POLICY_RANGE_MIN_M
from services.transport import ZenohConfig, check_zenoh_config, open_session, stop_on_signals

TOKEN = "ros2-bridge"
"""The bridge's liveliness name under its world (`hnrn/<world>/ros2-bridge/alive`)."""


@dataclass
class Ros2BridgeConfig:
    world: str = "w0"
    node_name: str = "hnrn_fleet_bridge"
    goal_every: int = 10
    """Steps between goal_pose messages (and whenever a goal changes; transient local)."""
    result_file: str | None = None
    """Write the counts and the CPU used per bridged state here (JSON) at exit."""
    zenoh: ZenohConfig = field(default_factory=ZenohConfig)


class FleetBridge:
    """Zenoh fleet -> ROS 2 topics (see the module doc). `close()` undeclares, then shuts rclpy."""

    def __init__(self, config: Ros2BridgeConfig, session, ros):
        from services.ros2_node import qos, rclpy_kit

        self.cfg = config
        self.session = session
        self.ros = ros
        self.node = ros.node
        self.kit = rclpy_kit()
        self._qos = {k: qos(k) for k in ("sensor", "reliable", "clock", "tf")}
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

        self._goal_qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                    durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self._lock = threading.Lock()
        self.pubs: dict[str, dict] = {}
        self._goals: dict[str, tuple[float, float]] = {}
        self._beams: dict[str, int] = {}
        self.counts = {"state": 0, "cmd_vel": 0, "clock": 0, "rejected": 0}
        self.state_cpu_ns = 0
        self.tick_cpu: list[float] = []
        """Process CPU seconds at the first and the latest clock tick: CPU per step between them."""
        self.clock_pub = self.node.create_publisher(self.kit.Clock, "/clock", self._qos["clock"])
        self.tf_pub = self.node.create_publisher(self.kit.TFMessage, "/tf", self._qos["tf"]) \
            if self.kit.TFMessage is not None else None
        w = config.world
        self.subs = [
            session.declare_subscriber(f"hnrn/{w}/*/state", self._on_state),
            session.declare_subscriber(f"hnrn/{w}/*/cmd_vel", self._on_cmd),
            session.declare_subscriber(msg.world_key(w, "clock"), self._on_clock),
        ]
        self.token = session.liveliness().declare_token(msg.alive_key(w, TOKEN))

    def _robot_pubs(self, robot: str) -> dict:
        pubs = self.pubs.get(robot)
        if pubs is not None:
            return pubs
        with self._lock:
            pubs = self.pubs.get(robot)
            if pubs is None:
                k, n, q = self.kit, self.node, self._qos
                pubs = {
                    "scan": n.create_publisher(k.LaserScan, rm.topic(robot, "scan"), q["sensor"]),
                    "odom": n.create_publisher(k.Odometry, rm.topic(robot, "odom"), q["reliable"]),
                    "goal_pose": n.create_publisher(k.PoseStamped, rm.topic(robot, "goal_pose"), self._goal_qos),
                    "cmd_vel": n.create_publisher(k.TwistStamped, rm.topic(robot, "cmd_vel"), q["reliable"]),
                }
                self.pubs[robot] = pubs
        return pubs

    def _on_state(self, sample) -> None:
        t0 = time.thread_time_ns()
        key = str(sample.key_expr)
        try:
            robot = msg.parse_key(key)[1]
            # the beam count this robot's states had so far: the decoder's fast path (raw doubles)
            s = msg.decode_state(sample.payload.to_bytes(), key, robot=robot, n_beams=self._beams.get(robot))
        except msg.DecodeError as exc:
            if exc.reason == "size" and robot in self._beams:
                del self._beams[robot]  # another beam count from now on: learnt again from the next state
            self.counts["rejected"] += 1
            return
        if s.ranges is not None and robot not in self._beams:
            self._beams[robot] = s.ranges.size
        k = self.kit
        pubs = self._robot_pubs(s.robot)
        if s.ranges is not None:
            pubs["scan"].publish(cdr.laser_scan(s.stamp_ns, s.robot, s.ranges, POLICY_RANGE_MIN_M, s.range_max_m))
        pubs["odom"].publish(cdr.odometry(s.stamp_ns, s.robot, s.x, s.y, s.yaw, s.v_mps, s.w_rps))
        goal = (s.goal_x, s.goal_y)
        if self._goals.get(s.robot) != goal or s.step % self.cfg.goal_every == 0:
            self._goals[s.robot] = goal
            pubs["goal_pose"].publish(cdr.goal_pose(s.stamp_ns, s.robot, s.goal_x, s.goal_y))
        if self.tf_pub is not None:
            self.tf_pub.publish(rm.tf_message(k, rm.robot_transforms(k, s.stamp_ns, s.robot, s.x, s.y, s.yaw)))
        self.counts["state"] += 1
        self.state_cpu_ns += time.thread_time_ns() - t0

    def _on_cmd(self, sample) -> None:
        key = str(sample.key_expr)
        try:
            robot = msg.parse_key(key)[1]
            c = msg.decode_cmd_vel(sample.payload.to_bytes(), key, robot=robot)
        except msg.DecodeError:
            self.counts["rejected"] += 1
            return
        self._robot_pubs(c.robot)["cmd_vel"].publish(cdr.twist_stamped(c.stamp_ns, rm.base_frame(c.robot), c.v_mps, c.w_rps))
        self.counts["cmd_vel"] += 1

    def _on_clock(self, sample) -> None:
        key = str(sample.key_expr)
        try:
            c = msg.decode_clock(sample.payload.to_bytes(), key)
        except msg.DecodeError:
            self.counts["rejected"] += 1
            return
        self.clock_pub.publish(cdr.clock(c.stamp_ns))
        self.counts["clock"] += 1
        now = time.process_time()
        if self.tick_cpu:
            self.tick_cpu[1:] = [now]
        else:
            self.tick_cpu = [now]

    def close(self) -> None:
        self.token.undeclare()
        for sub in self.subs:
            sub.undeclare()
        with self._lock:
            pass


def check_config(config: Ros2BridgeConfig) -> None:
    check_zenoh_config(config.zenoh)
    try:
        msg.world_key(config.world, "clock")
    except ValueError as exc:
        raise UserError(f"--world: {exc}") from None
    if config.goal_every < 1:
        raise UserError(f"goal_every must be >= 1, got {config.goal_every}")


def main(config: Ros2BridgeConfig) -> int:
    from services.ros2_node import RosNode, import_rclpy

    check_config(config)
    import_rclpy()
    stop = stop_on_signals()
    ros = RosNode(config.node_name)
    cpu0 = time.process_time()
    try:
        with open_session(config.zenoh) as session:
            bridge = FleetBridge(config, session, ros)
            tf = "with /tf" if bridge.tf_pub is not None else "without /tf (tf2_msgs not installed)"
            print(f"ros2-bridge: world {config.world} -> ROS 2 {tf}", file=sys.stderr, flush=True)
            try:
                while not stop.wait(0.5):
                    pass
            finally:
                bridge.close()
    finally:
        ros.close()
    counts = dict(bridge.counts)
    cpu = time.process_time() - cpu0
    ticks = bridge.tick_cpu
    per_step = (ticks[1] - ticks[0]) / (counts["clock"] - 1) if len(ticks) == 2 and counts["clock"] > 1 else None
    result = {"world": config.world, **counts, "robots": len(bridge.pubs), "tf": bridge.tf_pub is not None,
              "process_cpu_s": cpu, "cpu_per_step_ms": per_step * 1e3 if per_step is not None else None,
              "cpu_per_robot_step_us": per_step * 1e6 / len(bridge.pubs) if per_step is not None and bridge.pubs else None,
              "state_callback_us": bridge.state_cpu_ns / counts["state"] / 1e3 if counts["state"] else None}
    print(f"ros2-bridge: {counts['state']} states, {counts['cmd_vel']} commands, {counts['clock']} clock ticks bridged"
          + (f", {counts['rejected']} rejected" if counts["rejected"] else ""), file=sys.stderr)
    if config.result_file:
        with open(config.result_file, "w") as f:
            json.dump(result, f)
    return 0
