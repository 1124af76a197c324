"""The fleet bridge's hand-written CDR (services/ros2_cdr.py) is the CDR of the same messages
(services/ros2_msgs.py): byte for byte rosbags' serialization (zeroed padding), the length of
rclpy's (whose padding bytes are left uninitialised), and rclpy deserializes it to what it
deserializes from its own serialization."""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message

from services import ros2_cdr as cdr
from services import ros2_msgs as rm
from services.ros2_node import rclpy_kit
from tools.export_rosbag2 import rosbags_kit

KIT = rclpy_kit()
STORE, BAGKIT = rosbags_kit()
STAMPS = [0, 100_000_000, 1_234_567_891_011, 2**31 * 10**9 - 1]
ROBOTS = ["robot0", "robot12", "tb3_a/b"]  # frame names of every length modulo 4 and 8


@pytest.mark.parametrize("ns", STAMPS)
@pytest.mark.parametrize("robot", ROBOTS)
def test_every_message_is_the_cdr_of_the_rclpy_message(ns, robot):
    rng = np.random.default_rng(ns % 1000)
    ranges = rng.uniform(0.12, 3.5, 360)
    ranges[::7] = 3.5  # no return: +inf on the wire
    x, y, yaw, v, w = rng.uniform(-5, 5, 5)
    cases = [
        ("scan", cdr.laser_scan(ns, robot, ranges, 0.12, 3.5), lambda k: rm.laser_scan(k, ns, robot, ranges, 0.12, 3.5)),
        ("odom", cdr.odometry(ns, robot, x, y, yaw, v, w), lambda k: rm.odometry(k, ns, robot, x, y, yaw, v, w)),
        ("goal_pose", cdr.goal_pose(ns, robot, x, y), lambda k: rm.goal_pose(k, ns, robot, x, y)),
        ("cmd_vel", cdr.twist_stamped(ns, rm.base_frame(robot), v, w), lambda k: rm.twist_stamped(k, ns, robot, v, w)),
        ("clock", cdr.clock(ns), lambda k: rm.clock(k, ns)),
        ("twist", cdr.twist(v, w), lambda k: rm.twist(k, v, w)),
    ]
    for kind, ours, build in cases:
        message = build(KIT)
        assert ours == bytes(STORE.serialize_cdr(build(BAGKIT), rm.TYPES[kind])), kind
        assert len(ours) == len(serialize_message(message)), kind
        cls = type(message)  # compared after a round trip: rclpy keeps a float32 field's double until serialized
        assert deserialize_message(ours, cls) == deserialize_message(serialize_message(message), cls), kind


def test_the_odometry_to_tf_relay_gives_the_bridges_transforms():
    """deploy/ros2/odom_to_tf.py (run where tf2_msgs exists) builds what the bridge's /tf holds."""
    import importlib.util
    from pathlib import Path

    from geometry_msgs.msg import TransformStamped

    path = Path(__file__).resolve().parents[2] / "deploy" / "ros2" / "odom_to_tf.py"
    spec = importlib.util.spec_from_file_location("odom_to_tf", path)
    relay = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(relay)
    odom = rm.odometry(KIT, 1_500_000_000, "robot3", 1.5, -0.5, 0.7, 0.2, 0.1)
    ours = relay.transforms(odom, "robot3", TransformStamped)
    bridge = rm.robot_transforms(KIT, 1_500_000_000, "robot3", 1.5, -0.5, 0.7)
    assert ours == bridge


@pytest.mark.parametrize("frame", ["", "a", "base_scan", "tb3_a/base_scan"])  # every length modulo 4 and 8
def test_the_drive_bridge_reads_rclpys_scan_and_odometry_cdr(frame):
    from geometry_msgs.msg import Quaternion
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import LaserScan

    rng = np.random.default_rng(len(frame))
    scan = LaserScan(angle_min=-0.5, angle_increment=0.01, range_min=0.12, range_max=3.5)
    scan.header.frame_id = frame
    scan.header.stamp.sec, scan.header.stamp.nanosec = 12, 345_678_901
    scan.ranges = rng.uniform(0.0, 4.0, 271).astype(np.float32).tolist()
    scan.intensities = [1.0, 2.0]
    got = cdr.read_laser_scan(serialize_message(scan))
    assert got.stamp_ns == 12_345_678_901
    assert (got.angle_min, got.angle_increment, got.range_min, got.range_max) == tuple(
        float(np.float32(v)) for v in (-0.5, 0.01, 0.12, 3.5))
    assert got.ranges.tolist() == np.asarray(scan.ranges, np.float32).tolist()

    odom = Odometry(child_frame_id=frame + "x")
    odom.header.frame_id = frame
    p = odom.pose.pose.position
    p.x, p.y = rng.uniform(-5, 5, 2)
    odom.pose.pose.orientation = Quaternion(x=0.1, y=0.2, z=0.3, w=0.9)
    odom.pose.covariance = rng.uniform(-1, 1, 36).tolist()
    odom.twist.twist.linear.x, odom.twist.twist.angular.z = 0.2, -1.5
    odom.twist.twist.linear.y = 7.0
    assert cdr.read_odometry(serialize_message(odom)) == (p.x, p.y, 0.1, 0.2, 0.3, 0.9, 0.2, -1.5)

    from services.ros2_node import odometry_fields, scan_fields

    data = serialize_message(scan)
    assert scan_fields(data).stamp_ns == got.stamp_ns and scan_fields(data).ranges.tolist() == got.ranges.tolist()
    assert odometry_fields(serialize_message(odom)) == cdr.read_odometry(serialize_message(odom))
    with pytest.raises(ValueError):
        cdr.read_laser_scan(data[:len(data) - 4 * 2 - 4 - 8])  # ranges cut short
    with pytest.raises(ValueError):
        cdr.read_odometry(serialize_message(odom)[:60])
    assert cdr.read_laser_scan(b"\x00\x07" + data[2:]) is None  # XCDR2: left to rclpy
