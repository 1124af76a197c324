"""`hnrn launch --ros2`: a plain rclpy listener sees every robot's scan, odom, goal and command,
and /clock, with the types, frames and QoS docs/ros2.md gives. The same run's recording is
exported to rosbag2 and read back (rosbags) and deserialized (rclpy)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from tests.ros2.rosenv import RosTestNode, new_domain_id, ros_env, wait_until

ROBOTS = [f"robot{i}" for i in range(4)]
STEPS = 40
STEP_NS = 100_000_000  # the simulation's dt


@pytest.fixture(scope="module")
def fleet_run(tmp_path_factory):
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
    from geometry_msgs.msg import PoseStamped, TwistStamped
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import LaserScan

    tmp = tmp_path_factory.mktemp("fleet")
    domain = new_domain_id()
    got: dict[str, list] = {}
    lock = threading.Lock()

    def keep(name):
        def cb(m):
            with lock:
                got.setdefault(name, []).append(m)
        return cb

    reliable = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
    goal_qos = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    with RosTestNode("fleet_listener", domain) as t:
        n = t.node
        subs = [n.create_subscription(Clock, "/clock", keep("clock"),
                                      QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))]
        for r in ROBOTS:
            subs += [n.create_subscription(LaserScan, f"/{r}/scan", keep(f"{r}/scan"), qos_profile_sensor_data),
                     n.create_subscription(Odometry, f"/{r}/odom", keep(f"{r}/odom"), reliable),
                     n.create_subscription(PoseStamped, f"/{r}/goal_pose", keep(f"{r}/goal_pose"), goal_qos),
                     n.create_subscription(TwistStamped, f"/{r}/cmd_vel", keep(f"{r}/cmd_vel"), reliable)]
        record = tmp / "run.mcap"
        proc = subprocess.Popen(
            [sys.executable, "-m", "tools.cli", "launch", "--scenario", "circle-4", "--mode", "realtime", "--max-steps",
             str(STEPS), "--ros2", "--record", str(record), "--no-progress", "--json", "--log-dir", str(tmp / "logs")],
            env=ros_env(domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            cwd=Path(__file__).resolve().parents[2])
        # the bridge's publishers, as the ROS graph shows them (polled while the run goes on)
        graph = wait_until(lambda: _full(_graph(n)), 60.0, "the bridge's topics")
        out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err[-3000:]
    return {"got": got, "graph": graph, "record": record, "result": json.loads(out.strip().splitlines()[-1]),
            "log_dir": tmp / "logs"}


def _graph(node) -> dict:
    names = dict(node.get_topic_names_and_types())
    out = {"types": names}
    for r in ROBOTS:
        for t in ("scan", "odom", "goal_pose", "cmd_vel"):
            out[f"/{r}/{t}"] = [i.qos_profile for i in node.get_publishers_info_by_topic(f"/{r}/{t}")]
    out["/clock"] = [i.qos_profile for i in node.get_publishers_info_by_topic("/clock")]
    out["hashes"] = {t: str(i.topic_type_hash) for t in ("/robot0/scan", "/robot0/odom", "/robot0/goal_pose",
                                                          "/robot0/cmd_vel", "/clock")
                     for i in node.get_publishers_info_by_topic(t)}
    return out


def _stamps_ns(msgs) -> list[int]:
    return [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in msgs]


def _full(graph: dict) -> dict | None:
    return graph if all(graph[f"/{r}/{t}"] for r in ROBOTS for t in ("scan", "odom", "goal_pose", "cmd_vel")) else None


@pytest.mark.slow
def test_every_robot_is_on_its_topics_with_types_and_qos(fleet_run):
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    types, graph = fleet_run["graph"]["types"], fleet_run["graph"]
    for r in ROBOTS:
        assert types[f"/{r}/scan"] == ["sensor_msgs/msg/LaserScan"]
        assert types[f"/{r}/odom"] == ["nav_msgs/msg/Odometry"]
        assert types[f"/{r}/goal_pose"] == ["geometry_msgs/msg/PoseStamped"]
        assert types[f"/{r}/cmd_vel"] == ["geometry_msgs/msg/TwistStamped"]
        assert [q.reliability for q in graph[f"/{r}/scan"]] == [ReliabilityPolicy.BEST_EFFORT]
        assert [q.reliability for q in graph[f"/{r}/odom"]] == [ReliabilityPolicy.RELIABLE]
        assert [q.reliability for q in graph[f"/{r}/cmd_vel"]] == [ReliabilityPolicy.RELIABLE]
        assert [q.durability for q in graph[f"/{r}/goal_pose"]] == [DurabilityPolicy.TRANSIENT_LOCAL]
    assert types["/clock"] == ["rosgraph_msgs/msg/Clock"]
    got = fleet_run["got"]
    for r in ROBOTS:
        for t in ("scan", "odom", "goal_pose", "cmd_vel"):
            assert len(got.get(f"{r}/{t}", [])) > 0, f"no {t} from {r}"
        # Discovery under load can take a good part of the run, so how much arrives before the
        # listener is matched is not asserted; from then on the streams flow to the run's end.
        scans, cmds = (_stamps_ns(got[f"{r}/{t}"]) for t in ("scan", "cmd_vel"))
        assert scans[-1] >= (STEPS - 1) * STEP_NS and cmds[-1] >= (STEPS - 1) * STEP_NS, (scans[-1], cmds[-1])
        assert all(b - a == STEP_NS for a, b in zip(cmds, cmds[1:])), "a reliable cmd_vel was lost"
        assert all(b > a for a, b in zip(scans, scans[1:]))
        assert len(scans) >= 5 and len(scans) >= (scans[-1] - scans[0]) // STEP_NS // 2  # best effort: few lost


@pytest.mark.slow
def test_scans_odometry_goals_and_commands_carry_the_frames_and_the_simulation_time(fleet_run):
    got = fleet_run["got"]
    for r in ROBOTS:
        scans = got[f"{r}/scan"]
        for s in scans:
            assert s.header.frame_id == f"{r}/base_scan"
            assert len(s.ranges) == 360 and s.angle_min == 0.0
            assert math.isclose(s.angle_increment, 2 * math.pi / 360, rel_tol=1e-6)
            assert math.isclose(s.range_min, 0.12, rel_tol=1e-6) and math.isclose(s.range_max, 3.5, rel_tol=1e-6)
            finite = [v for v in s.ranges if math.isfinite(v)]
            assert all(0.12 - 1e-6 <= v < 3.5 for v in finite)
            assert all(v == math.inf for v in s.ranges if not math.isfinite(v))
            ns = s.header.stamp.sec * 10**9 + s.header.stamp.nanosec
            assert ns % 100_000_000 == 0  # a step of the simulation (dt 0.1 s)
        assert any(math.isfinite(v) for s in scans for v in s.ranges)  # the other robots, seen
        odom = got[f"{r}/odom"]
        assert all(o.header.frame_id == f"{r}/odom" and o.child_frame_id == f"{r}/base_footprint" for o in odom)
        # the robots drive: odometry moves, and its stamps are the scans' stamps
        xs = [(o.pose.pose.position.x, o.pose.pose.position.y) for o in odom]
        assert math.dist(xs[0], xs[-1]) > 0.1
        assert {o.header.stamp.sec * 10**9 + o.header.stamp.nanosec for o in odom} >= \
            {s.header.stamp.sec * 10**9 + s.header.stamp.nanosec for s in scans[-5:]}
        assert all(g.header.frame_id == f"{r}/odom" for g in got[f"{r}/goal_pose"])
        cmds = got[f"{r}/cmd_vel"]
        assert all(c.header.frame_id == f"{r}/base_footprint" for c in cmds)
        assert any(abs(c.twist.linear.x) > 0.01 for c in cmds)


@pytest.mark.slow
def test_clock_is_the_simulation_time_and_never_goes_back(fleet_run):
    clock = [c.clock.sec * 10**9 + c.clock.nanosec for c in fleet_run["got"]["clock"]]
    assert len(clock) >= STEPS // 2
    assert all(b > a for a, b in zip(clock, clock[1:]))
    assert all(ns % 100_000_000 == 0 for ns in clock)
    bridge = json.loads((fleet_run["log_dir"] / "ros2-bridge-result.json").read_text())
    assert bridge["rejected"] == 0 and bridge["robots"] == 4 and bridge["state"] >= 4 * STEPS


@pytest.mark.slow
def test_the_recording_exports_to_a_rosbag2_folder_that_rclpy_deserializes(fleet_run, tmp_path):
    from geometry_msgs.msg import PoseStamped, TwistStamped
    from nav_msgs.msg import Odometry
    from rclpy.serialization import deserialize_message
    from rosbags.rosbag2 import Reader
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import LaserScan

    out = tmp_path / "bag"
    done = subprocess.run([sys.executable, "-m", "tools.cli", "export", "rosbag2", str(fleet_run["record"]), str(out),
                           "--json"], capture_output=True, text=True, timeout=120, cwd=Path(__file__).resolve().parents[2])
    assert done.returncode == 0, done.stderr[-2000:]
    assert (out / "metadata.yaml").exists() and len(list(out.glob("*.mcap"))) == 1
    classes = {"sensor_msgs/msg/LaserScan": LaserScan, "nav_msgs/msg/Odometry": Odometry,
               "geometry_msgs/msg/PoseStamped": PoseStamped, "geometry_msgs/msg/TwistStamped": TwistStamped,
               "rosgraph_msgs/msg/Clock": Clock}
    seen: dict[str, list] = {}
    meta = (out / "metadata.yaml").read_text()
    assert "storage_identifier: mcap" in meta and "version: 9" in meta
    # the bag's type hashes are those the live rclpy publishers announce for the same types
    hashes = fleet_run["graph"]["hashes"]
    assert len(hashes) == 5 and all(h.startswith("RIHS01_") and h in meta for h in hashes.values())
    with Reader(out) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        for r in ROBOTS:
            assert types[f"/{r}/scan"] == "sensor_msgs/msg/LaserScan" and types[f"/{r}/odom"] == "nav_msgs/msg/Odometry"
            assert types[f"/{r}/cmd_vel"] == "geometry_msgs/msg/TwistStamped"
            assert types[f"/{r}/goal_pose"] == "geometry_msgs/msg/PoseStamped"
        assert types["/clock"] == "rosgraph_msgs/msg/Clock" and types["/tf"] == "tf2_msgs/msg/TFMessage"
        tf_raw = []
        for conn, stamp, raw in reader.messages():
            if conn.topic == "/tf":
                tf_raw.append(raw)
                continue
            m = deserialize_message(raw, classes[conn.msgtype])  # rclpy reads what rosbags wrote
            seen.setdefault(conn.topic, []).append((stamp, m))
    for r in ROBOTS:
        scans = seen[f"/{r}/scan"]
        assert len(scans) >= STEPS
        for stamp, s in scans:
            assert s.header.frame_id == f"{r}/base_scan" and len(s.ranges) == 360
            assert stamp == s.header.stamp.sec * 10**9 + s.header.stamp.nanosec  # bag time = simulation time
        assert all(o.child_frame_id == f"{r}/base_footprint" for _, o in seen[f"/{r}/odom"])
        assert len(seen[f"/{r}/cmd_vel"]) >= STEPS - 1
    clock = [c.clock.sec * 10**9 + c.clock.nanosec for _, c in seen["/clock"]]
    assert clock == sorted(clock) and len(clock) >= STEPS
    # /tf: rclpy has no tf2_msgs here; rosbags reads its own CDR back
    from rosbags.typesys import Stores, get_typestore

    tf = get_typestore(Stores.ROS2_JAZZY).deserialize_cdr(tf_raw[-1], "tf2_msgs/msg/TFMessage")
    frames = {(t.header.frame_id, t.child_frame_id) for t in tf.transforms}
    assert len(tf_raw) >= 4 * STEPS and len(frames) == 3
    assert ("world", tf.transforms[0].child_frame_id) in frames and tf.transforms[1].child_frame_id.endswith("/base_footprint")
