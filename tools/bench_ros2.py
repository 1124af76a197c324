"""`hnrn bench ros2 --json`: what the ROS 2 bridges cost.

1. Round trip scan -> cmd_vel, measured on three paths at once with the same 360-beam scans at
   10 Hz from this process's rclpy node, taking turns within each 100 ms (so all meet the same
   machine load); each command carries its scan's stamp:
   - `rclpy`: to a plain rclpy echo process and back (ROS 2's own two hops, no policy);
   - `rclpy_policy`: to one rclpy node with the HNRN policy inside (`tools/bench_ros2_policy.py`:
     per scan what the drive's bridge and agent compute between them, with their functions and
     the bridge's ROS side), the alternative to the bridge in ROS 2 alone;
   - `bridge`: to `hnrn drive --ros2 --step-on scan` (the bridge: DDS -> Zenoh -> the agent
     process and its policy -> Zenoh -> DDS) and back.
   `bridge_added_ms` is bridge p50 - rclpy p50 (the goal: at most 1 ms), which includes the
   agent's policy compute (`agent_policy_ms_p50`, reported by each command);
   `bridge_added_without_policy_ms` leaves that out. `bridge_added_over_rclpy_policy_ms` is
   bridge p50 - rclpy_policy p50: both run the same policy on the same scans, so it is what the
   bridge's architecture (the agent in its own process, over Zenoh) costs;
   `rclpy_policy_compute_ms_p50` is the policy's time in that node (the span the agent reports),
   `rclpy_policy_callback_ms_p50` its whole scan callback (scan in to command published).
   `--policy-executor rclpy` serves that node's subscriptions with rclpy's SingleThreadedExecutor
   (as the echo's) instead of the bridge's SubscriptionLoop: the executor's share.
2. The fleet bridge (`hnrn launch --ros2`, realtime, 32 robots by default, a listener here on
   every scan and odometry topic): its process CPU per step between the first and the last
   clock tick, per robot.

Each part runs on a ROS domain of its own (`--domain-id D`: D and D + 1) with localhost-only
discovery. Figures, not checks: nothing here fails on a slow machine.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from deploy.supervisor import one_blas_thread
from hnrn_core.errors import UserError

ROOT = Path(__file__).resolve().parent.parent

ECHO = r"""
import sys, rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import LaserScan
from geometry_msgs.msg import TwistStamped
rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
node = rclpy.create_node("hnrn_bench_echo")
pub = node.create_publisher(TwistStamped, "/echo/cmd_vel", QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
def on_scan(m):
    out = TwistStamped()
    out.header = m.header
    out.twist.linear.x = 0.1
    pub.publish(out)
node.create_subscription(LaserScan, "/echo/scan", on_scan, qos_profile_sensor_data)
try:
    rclpy.spin(node)
except BaseException:
    pass
"""


def add_arguments(p) -> None:
    p.add_argument("--samples", type=int, default=100, help="round trips per path (at 10 Hz; default 100)")
    p.add_argument("--robots", type=int, default=32, help="robots of the fleet-bridge run (default 32)")
    p.add_argument("--steps", type=int, default=100, help="realtime steps of the fleet-bridge run (default 100)")
    p.add_argument("--skip-fleet", action="store_true", help="only the round trip")
    p.add_argument("--policy-executor", choices=("loop", "rclpy"), default="loop",
                   help="what serves the rclpy_policy node's subscriptions: loop, the bridge's own SubscriptionLoop "
                        "(default: the two paths differ by the bridge's architecture only), or rclpy's "
                        "SingleThreadedExecutor (as a node written with rclpy's usual API)")
    p.add_argument("--domain-id", type=int, default=None, metavar="D",
                   help="ROS domain of the round trip, D + 1 the fleet run's (0-231; default: a random one in 150-229, "
                        "away from the robots' usual domains)")
    p.add_argument("--json", action="store_true", help="print the figures as one JSON line")


def _env(domain: int) -> dict:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
    env.pop("ROS_LOCALHOST_ONLY", None)
    return env


class _Node:
    def __init__(self, domain: int):
        from services.ros2_node import import_rclpy

        rclpy = import_rclpy()
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        self.rclpy = rclpy
        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("hnrn_bench", context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self):
        try:
            self.ex.spin()
        except Exception:  # noqa: BLE001 - shutdown
            pass

    def close(self):
        self.ex.shutdown(timeout_sec=2.0)
        self.thread.join(timeout=2.0)
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.ctx)


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _quantiles(samples_ms: list[float]) -> dict:
    a = np.asarray(samples_ms)
    return {"n": int(a.size), "p50_ms": round(float(np.median(a)), 3), "p90_ms": round(float(np.quantile(a, 0.9)), 3),
            "p99_ms": round(float(np.quantile(a, 0.99)), 3)} if a.size else {"n": 0}


def _round_trips(node, paths: list[tuple[str, subprocess.Popen, bool]], samples: int) -> dict[str, list[float]]:
    """For each path (namespace, its process, with odometry): scans at 10 Hz on /ns/scan; ms
    until the /ns/cmd_vel carrying each scan's stamp is back. The paths take turns within each
    period (path j's scan at j / len(paths) of it), so all see the same machine and its load."""
    from geometry_msgs.msg import TwistStamped
    from nav_msgs.msg import Odometry
    from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
    from sensor_msgs.msg import LaserScan

    reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    sent: dict[str, dict[int, int]] = {ns: {} for ns, _, _ in paths}
    got: dict[str, list[float]] = {ns: [] for ns, _, _ in paths}

    def on_cmd(ns):
        def cb(m):
            t = time.perf_counter_ns()
            t0 = sent[ns].pop(m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec, None)
            if t0 is not None:
                got[ns].append((t - t0) / 1e6)
        return cb

    pubs = {}
    for ns, _, with_odom in paths:
        pubs[ns] = (node.create_publisher(LaserScan, f"/{ns}/scan", qos_profile_sensor_data),
                    node.create_publisher(Odometry, f"/{ns}/odom", reliable) if with_odom else None)
        node.create_subscription(TwistStamped, f"/{ns}/cmd_vel", on_cmd(ns), reliable)
    deadline = time.monotonic() + 60.0
    for ns, proc, _ in paths:
        while pubs[ns][0].get_subscription_count() == 0 or node.count_publishers(f"/{ns}/cmd_vel") == 0:
            if time.monotonic() > deadline or proc.poll() is not None:
                said = proc.stderr.read()[-500:] if proc.poll() is not None and proc.stderr is not None else ""
                raise UserError(f"the bench's ROS 2 peer on /{ns} did not come up (exit code {proc.poll()}) {said!s}")
            time.sleep(0.05)
    scans = {}
    for ns, _, _ in paths:
        scan = LaserScan()
        scan.header.frame_id = f"{ns}/base_scan"
        scan.angle_increment = 2 * np.pi / 360
        scan.angle_max = scan.angle_increment * 359
        scan.range_min, scan.range_max = 0.12, 3.5
        scans[ns] = scan
    rng = np.random.default_rng(0)
    odom = Odometry()
    odom.pose.pose.orientation.w = 1.0
    warm = 10
    total = samples + warm
    period = 0.1
    start = time.monotonic()
    for i in range(total * 3):  # scans until enough answers came (the bridge needs a few to start)
        if all(len(g) >= total for g in got.values()):
            break
        ranges = rng.uniform(0.5, 3.5, 360).astype(np.float32).tolist()
        stamp = 1_000_000_000 + i * 100_000_000
        for j, (ns, _, _) in enumerate(paths):
            time.sleep(max(0.0, start + (i + j / len(paths)) * period - time.monotonic()))
            scan_pub, odom_pub = pubs[ns]
            if odom_pub is not None:
                odom.header.stamp = node.get_clock().now().to_msg()
                odom_pub.publish(odom)
            scan = scans[ns]
            scan.ranges = ranges
            scan.header.stamp.sec, scan.header.stamp.nanosec = stamp // 1_000_000_000, stamp % 1_000_000_000
            sent[ns][stamp] = time.perf_counter_ns()
            scan_pub.publish(scan)
    time.sleep(0.2)
    return {ns: g[warm:] for ns, g in got.items()}


def round_trip(samples: int, domain: int, policy_executor: str = "loop") -> dict:
    node = _Node(domain)
    env = _env(domain)
    out = {"domain_id": domain, "rclpy_policy_executor": policy_executor}
    echo = drive = policy = None
    try:
        echo = subprocess.Popen([sys.executable, "-c", ECHO], env=env, stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE, cwd=ROOT)
        # BLAS at one thread, as the drive's agent runs its policy
        policy = subprocess.Popen([sys.executable, "-m", "tools.bench_ros2_policy", "--robot", "policy", "--goal", "1000",
                                   "0", "--timeout", str(samples / 10 + 90), "--executor", policy_executor],
                                  env=one_blas_thread(dict(env)),
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
        log_dir = tempfile.mkdtemp(prefix="hnrn-bench-ros2-")
        drive = subprocess.Popen(
            [sys.executable, "-m", "tools.cli", "drive", "--ros2", "--robot", "bench", "--goal", "1000", "0",
             "--step-on", "scan", "--cmd-vel-type", "TwistStamped", "--timeout", str(samples / 10 + 90), "--json",
             "--log-dir", log_dir], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
        got = _round_trips(node.node, [("echo", echo, False), ("bench", drive, True), ("policy", policy, True)], samples)
        out["rclpy"], out["bridge"] = _quantiles(got["echo"]), _quantiles(got["bench"])
        out["rclpy_policy"] = _quantiles(got["policy"])
    finally:
        for proc in (echo, drive, policy):
            if proc is not None:
                _stop(proc)
        node.close()
    in_node = _summary(policy)
    if in_node is not None:
        us, cb_us = in_node.get("policy_us_p50"), in_node.get("callback_us_p50")
        out["rclpy_policy_compute_ms_p50"] = round(us / 1e3, 3) if us is not None else None  # as the agent's
        # the node's scan callback, scan in to command published (read, convert, policy, write)
        out["rclpy_policy_callback_ms_p50"] = round(cb_us / 1e3, 3) if cb_us is not None else None
    drove = _summary(drive)
    if drove is not None:
        policy_us, agent_us = drove.get("agent_policy_us_p50"), drove.get("agent_round_trip_us_p50")
        out["agent_policy_ms_p50"] = round(policy_us / 1e3, 3) if policy_us is not None else None
        # state put -> command back in the bridge: Zenoh both ways and the whole agent step
        out["zenoh_agent_round_trip_ms_p50"] = round(agent_us / 1e3, 3) if agent_us is not None else None
    if out["rclpy"].get("n") and out["bridge"].get("n"):
        out["bridge_added_ms"] = round(out["bridge"]["p50_ms"] - out["rclpy"]["p50_ms"], 3)
        if out.get("agent_policy_ms_p50") is not None:
            # what the bridge and Zenoh add, the policy's own compute aside
            out["bridge_added_without_policy_ms"] = round(out["bridge_added_ms"] - out["agent_policy_ms_p50"], 3)
        out["goal_added_ms_max"] = 1.0
    if out["rclpy_policy"].get("n") and out["bridge"].get("n"):
        # both paths run the same policy on the same scans: what the bridge's architecture costs
        out["bridge_added_over_rclpy_policy_ms"] = round(out["bridge"]["p50_ms"] - out["rclpy_policy"]["p50_ms"], 3)
    return out


def _summary(proc: subprocess.Popen) -> dict | None:
    """The last JSON line a finished peer printed (its own figures), or None."""
    lines = [x for x in proc.stdout.read().splitlines() if x.startswith("{")]
    return json.loads(lines[-1]) if lines else None


def fleet(robots: int, steps: int, domain: int) -> dict:
    from nav_msgs.msg import Odometry
    from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
    from sensor_msgs.msg import LaserScan

    node = _Node(domain)
    received = {"scan": 0, "odom": 0}

    def count(kind):
        def cb(_m):
            received[kind] += 1
        return cb

    for i in range(robots):
        node.node.create_subscription(LaserScan, f"/robot{i}/scan", count("scan"), qos_profile_sensor_data)
        node.node.create_subscription(Odometry, f"/robot{i}/odom", count("odom"),
                                      QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    log_dir = Path(tempfile.mkdtemp(prefix="hnrn-bench-ros2-fleet-"))
    try:
        done = subprocess.run(
            [sys.executable, "-m", "tools.cli", "launch", "--scenario", f"circle-{robots}", "--mode", "realtime",
             "--max-steps", str(steps), "--ros2", "--no-progress", "--json", "--log-dir", str(log_dir)],
            env=_env(domain), capture_output=True, text=True, cwd=ROOT, timeout=steps / 10 + 240)
    finally:
        node.close()
    if done.returncode != 0:
        raise UserError(f"the fleet run failed (exit code {done.returncode}): {done.stderr.strip()[-500:]}")
    bridge = json.loads((log_dir / "ros2-bridge-result.json").read_text())
    return {"robots": robots, "steps": steps, "domain_id": domain,
            "bridge_cpu_per_step_ms": _round(bridge.get("cpu_per_step_ms")),
            "bridge_cpu_per_robot_step_us": _round(bridge.get("cpu_per_robot_step_us")),
            "state_callback_us": _round(bridge.get("state_callback_us")), "states_bridged": bridge.get("state"),
            "listener_received": received, "tf": bridge.get("tf"), "log_dir": str(log_dir)}


def _round(v, nd: int = 1):
    return None if v is None else round(float(v), nd)


def run(args) -> int:
    if args.samples < 1 or args.robots < 1 or args.steps < 2:
        raise UserError("--samples and --robots must be >= 1, --steps >= 2")
    domain = random.randint(150, 229) if args.domain_id is None else args.domain_id
    if not 0 <= domain <= 231:
        raise UserError("--domain-id must be in 0-231 (the fleet run takes D + 1, at most 232)")
    result = {"round_trip": round_trip(args.samples, domain, args.policy_executor)}
    if not args.skip_fleet:
        result["fleet_bridge"] = fleet(args.robots, args.steps, domain + 1)
    if args.json:
        print(json.dumps(result))
    else:
        rt = result["round_trip"]
        print(f"scan -> cmd_vel p50: rclpy {rt['rclpy'].get('p50_ms')} ms, rclpy with the policy "
              f"{rt['rclpy_policy'].get('p50_ms')} ms, bridge {rt['bridge'].get('p50_ms')} ms (adds "
              f"{rt.get('bridge_added_ms')} ms over rclpy, {rt.get('bridge_added_over_rclpy_policy_ms')} ms over rclpy "
              f"with the policy)")
        if "fleet_bridge" in result:
            fb = result["fleet_bridge"]
            print(f"fleet bridge, {fb['robots']} robots: {fb['bridge_cpu_per_robot_step_us']} us CPU per robot per step")
    return 0
