"""The `rclpy_policy` path of `hnrn bench ros2`: the HNRN policy inside one rclpy node.

The alternative to `hnrn drive` a roboticist has in ROS 2 alone: one process that subscribes to
/NS/scan and /NS/odom, turns each scan into the policy's observation, runs the policy and
publishes its command on /NS/cmd_vel with the scan's stamp. Per scan it does what
`hnrn drive --step-on scan` and its agent process do between them, with their own functions (the
scan read and resampled and the pose taken from odometry as the drive's bridge does, the state,
observation and command as its agent builds them), so its commands are theirs bit for bit
(tests/services/test_ros2_policy_step.py). Its ROS side is the bridge's too: the subscription
loop of `services.ros2_node`, scans and odometry read from their CDR bytes, the command written
as CDR. What the bench measures between this path and the bridge is therefore the bridge's
architecture alone: the agent in a process of its own, reached over Zenoh and back.

Run by the bench as `python -m tools.bench_ros2_policy --robot NS --goal X Y` on its
ROS_DOMAIN_ID (`--executor rclpy`: its callbacks from rclpy's SingleThreadedExecutor instead,
as a node written with rclpy's usual API spins, for the executor's share of the round trip). It ends on SIGTERM/SIGINT or after `--timeout` and prints one JSON line: scans,
commands, the policy's time per command (p50, the span the agent reports as `compute_us`) and
the scan callback's (scan in to command published).
"""

from __future__ import annotations

import argparse
import gc
import json
import sys
import time

import numpy as np

from hnrn_core.policies.base import PolicyBase
from hnrn_core.policies.registry import make_policy
from hnrn_core.training.transitions import robot_seed
from services import messages as msg
from services import ros2_convert as rc
from services.agent import command, observation, stop_counting
from services.ros2_drive import AGENT_ROBOT, state_values
from services.ros2_node import read_odometry, read_scan


class PolicyStep:
    """One robot's scan -> command, without ROS or Zenoh: what the drive's bridge and its agent
    compute for each scan (the bridge's `_on_scan` and `send_state`, the agent's `_act`, the
    bridge's `_on_cmd`). A scan before any odometry gets no command, as in the drive."""

    def __init__(self, goal: tuple[float, float], policy: PolicyBase | None = None, radius_m: float = rc.BURGER_RADIUS_M,
                 v_max_mps: float = rc.BURGER_V_MAX_MPS, w_max_rps: float = rc.BURGER_W_MAX_RPS):
        self.policy = stop_counting(make_policy("hnrn") if policy is None else policy)
        self.goal = (float(goal[0]), float(goal[1]))
        self.radius_m, self.v_max_mps, self.w_max_rps = radius_m, v_max_mps, w_max_rps
        self.index = msg.robot_index(AGENT_ROBOT)
        self._robot_ids = np.array([self.index])
        self._robot_ids.setflags(write=False)
        self.odom = None
        self.step = 0
        self.policy_ns: list[int] = []

    def on_odom(self, data: bytes, now: float) -> None:
        self.odom = read_odometry(data, now)

    def on_scan(self, data: bytes, now: float) -> tuple[int, float, float] | None:
        """(the scan's stamp ns, v, w) to publish, or None before odometry; ValueError for a
        malformed scan."""
        if self.odom is None:
            return None
        ranges, stamp = read_scan(data)
        _, _, v, w = self.odom
        state = msg.RobotState(*state_values(self.step, 0, rc.pose_at(*self.odom, now), v, w, self.goal, self.radius_m,
                                             ranges))
        if self.step == 0:
            self.policy.reset(1, robot_seed(state.seed, self.index))
        self.step += 1
        obs = observation(state, self._robot_ids)
        t0 = time.perf_counter_ns()
        v_mps, w_rps = command(self.policy.act(obs), rc.POLICY_V_MAX_MPS, rc.POLICY_W_MAX_RPS)
        if len(self.policy_ns) < 100_000:
            self.policy_ns.append(time.perf_counter_ns() - t0)
        return (stamp, *rc.scale_command(v_mps, w_rps, self.v_max_mps, self.w_max_rps))


def _p50_us(ns: list[int]) -> float | None:
    return round(float(np.median(ns)) / 1e3, 1) if ns else None


def _spin_with_rclpy(ros):
    """The node's callbacks from rclpy's SingleThreadedExecutor in a thread; returns its stop."""
    import threading

    from rclpy.executors import SingleThreadedExecutor

    ex = SingleThreadedExecutor(context=ros.context)
    ex.add_node(ros.node)
    thread = threading.Thread(target=ex.spin, name="rclpy-executor", daemon=True)
    thread.start()

    def stop() -> None:
        ex.shutdown(timeout_sec=2.0)
        thread.join(timeout=2.0)

    return stop


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.bench_ros2_policy", description=__doc__.split("\n\n")[0])
    p.add_argument("--robot", required=True, help="the ROS namespace (/NS/scan, /NS/odom, /NS/cmd_vel)")
    p.add_argument("--goal", type=float, nargs=2, required=True, metavar=("X", "Y"), help="in the odometry frame")
    p.add_argument("--timeout", type=float, default=600.0, help="end after this many seconds (default 600)")
    p.add_argument("--executor", choices=("loop", "rclpy"), default="loop",
                   help="loop: the bridge's SubscriptionLoop (default); rclpy: rclpy's SingleThreadedExecutor, as a "
                        "node written with rclpy's usual API spins")
    args = p.parse_args(argv)

    from geometry_msgs.msg import TwistStamped
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import LaserScan

    from services import ros2_cdr as cdr
    from services.ros2_node import RosNode, qos
    from services.transport import stop_on_signals

    stop = stop_on_signals()
    step = PolicyStep(tuple(args.goal))
    ns = args.robot.strip("/")
    ros = RosNode(f"hnrn_bench_policy_{ns}")
    pub = ros.node.create_publisher(TwistStamped, f"/{ns}/cmd_vel", qos("reliable"))
    frame = f"{ns}/base_footprint"
    scans, callback_ns = [0], []

    def on_scan(data: bytes) -> None:
        t0 = time.perf_counter_ns()
        scans[0] += 1
        try:
            out = step.on_scan(data, time.monotonic())
        except ValueError as exc:
            print(f"bench policy node: scan ignored: {exc}", file=sys.stderr)
            return
        if out is None:
            return
        stamp, v, w = out
        pub.publish(cdr.twist_stamped(stamp, frame, float(v), float(w)))
        if len(callback_ns) < 100_000:
            callback_ns.append(time.perf_counter_ns() - t0)

    def on_odom(data: bytes) -> None:
        try:
            step.on_odom(data, time.monotonic())
        except ValueError as exc:
            print(f"bench policy node: odometry ignored: {exc}", file=sys.stderr)

    ros.node.create_subscription(LaserScan, f"/{ns}/scan", on_scan, qos("sensor"), raw=True)
    ros.node.create_subscription(Odometry, f"/{ns}/odom", on_odom, qos("sensor"), raw=True)
    # as the drive and its agent do: what start-up loaded is out of the collector's sight
    gc.collect()
    gc.freeze()
    if args.executor == "loop":
        ros.spin_subscriptions()
        stop_spin = None
    else:
        stop_spin = _spin_with_rclpy(ros)
    try:
        stop.wait(args.timeout)
    finally:
        if stop_spin is not None:
            stop_spin()
        ros.close()
    print(json.dumps({"scans": scans[0], "commands": step.step, "policy_us_p50": _p50_us(step.policy_ns),
                      "callback_us_p50": _p50_us(callback_ns)}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
