"""The ROS 2 messages of the fleet, built once for two message libraries.

`MessageKit` names the classes to build with: rclpy's generated ones (`services/ros2_node.py`,
the live bridge) or rosbags' typestore classes (`tools/export_rosbag2.py`, recordings), which
take the same field names. So a live topic and an exported bag carry the same values.

What a robot `<r>` of the fleet is in ROS 2 (REP 105 names, one namespace per robot):
- `/<r>/scan` sensor_msgs/LaserScan in `<r>/base_scan`: 360 beams from angle 0 counter-clockwise,
  0.12-3.5 m, +inf where the beam sees nothing (REP 117);
- `/<r>/odom` nav_msgs/Odometry, `<r>/odom` -> `<r>/base_footprint`, pose and twist;
- `/<r>/goal_pose` geometry_msgs/PoseStamped, the robot's target;
- `/<r>/cmd_vel` geometry_msgs/TwistStamped, the command its agent sent;
- `/clock` rosgraph_msgs/Clock, the simulation time, and every header stamped with it;
- `/tf` tf2_msgs/TFMessage: `world` -> `<r>/odom` (identity: each robot's odometry is the
  simulation's exact pose), `<r>/odom` -> `<r>/base_footprint`, `<r>/base_footprint` ->
  `<r>/base_scan` (the simulated laser sits on the robot's centre, 0.172 m up as on a Burger).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from services.ros2_convert import BURGER_SCAN_Z_M

WORLD_FRAME = "world"


def odom_frame(robot: str) -> str:
    return f"{robot}/odom"


def base_frame(robot: str) -> str:
    return f"{robot}/base_footprint"


def scan_frame(robot: str) -> str:
    return f"{robot}/base_scan"


def topic(robot: str, name: str) -> str:
    return f"/{robot}/{name}"


TYPES = {
    "scan": "sensor_msgs/msg/LaserScan", "odom": "nav_msgs/msg/Odometry", "goal_pose": "geometry_msgs/msg/PoseStamped",
    "cmd_vel": "geometry_msgs/msg/TwistStamped", "twist": "geometry_msgs/msg/Twist", "clock": "rosgraph_msgs/msg/Clock", "tf": "tf2_msgs/msg/TFMessage",
}
"""ROS 2 type of each topic (`/<robot>/<name>`, `/clock`, `/tf`)."""


@dataclass
class MessageKit:
    """Message classes by short name, plus how a float32 / float64 array field is filled."""

    Time: Any
    Header: Any
    LaserScan: Any
    Odometry: Any
    PoseWithCovariance: Any
    TwistWithCovariance: Any
    Pose: Any
    Point: Any
    Quaternion: Any
    Twist: Any
    Vector3: Any
    PoseStamped: Any
    TwistStamped: Any
    Clock: Any
    TransformStamped: Any = None
    Transform: Any = None
    TFMessage: Any = None
    """None where tf2_msgs is not installed (no /tf then)."""
    f32: Callable = staticmethod(lambda a: np.asarray(a, dtype=np.float32))
    f64: Callable = staticmethod(lambda a: np.asarray(a, dtype=np.float64))


ZERO36 = np.zeros(36)


def stamp(kit: MessageKit, ns: int):
    return kit.Time(sec=int(ns) // 1_000_000_000, nanosec=int(ns) % 1_000_000_000)


def header(kit: MessageKit, ns: int, frame: str):
    return kit.Header(stamp=stamp(kit, ns), frame_id=frame)


def _quat(kit: MessageKit, yaw: float):
    return kit.Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2.0), w=math.cos(yaw / 2.0))


def _pose(kit: MessageKit, x: float, y: float, yaw: float, z: float = 0.0):
    return kit.Pose(position=kit.Point(x=float(x), y=float(y), z=float(z)), orientation=_quat(kit, float(yaw)))


def _twist(kit: MessageKit, v: float, w: float):
    return kit.Twist(linear=kit.Vector3(x=float(v), y=0.0, z=0.0), angular=kit.Vector3(x=0.0, y=0.0, z=float(w)))


def laser_scan(kit: MessageKit, ns: int, robot: str, ranges: np.ndarray, range_min_m: float, range_max_m: float,
               scan_time_s: float = 0.1):
    """The world's ranges (a beam that sees nothing reads `range_max_m`) as a LaserScan: +inf there."""
    r = np.asarray(ranges, dtype=np.float32)
    r = np.where(r >= np.float32(range_max_m), np.float32(np.inf), r)
    n = r.size
    inc = 2.0 * math.pi / n
    return kit.LaserScan(
        header=header(kit, ns, scan_frame(robot)), angle_min=0.0, angle_max=inc * (n - 1), angle_increment=inc,
        time_increment=0.0, scan_time=float(scan_time_s), range_min=float(range_min_m), range_max=float(range_max_m),
        ranges=kit.f32(r), intensities=kit.f32(np.zeros(0, np.float32)))


def odometry(kit: MessageKit, ns: int, robot: str, x: float, y: float, yaw: float, v: float, w: float):
    return kit.Odometry(
        header=header(kit, ns, odom_frame(robot)), child_frame_id=base_frame(robot),
        pose=kit.PoseWithCovariance(pose=_pose(kit, x, y, yaw), covariance=kit.f64(ZERO36)),
        twist=kit.TwistWithCovariance(twist=_twist(kit, v, w), covariance=kit.f64(ZERO36)))


def goal_pose(kit: MessageKit, ns: int, robot: str, x: float, y: float):
    """The target in the robot's odometry frame (the same as the world's, see the module doc)."""
    return kit.PoseStamped(header=header(kit, ns, odom_frame(robot)), pose=_pose(kit, x, y, 0.0))


def twist_stamped(kit: MessageKit, ns: int, robot: str, v: float, w: float):
    return kit.TwistStamped(header=header(kit, ns, base_frame(robot)), twist=_twist(kit, v, w))


def twist(kit: MessageKit, v: float, w: float):
    return _twist(kit, v, w)


def clock(kit: MessageKit, ns: int):
    return kit.Clock(clock=stamp(kit, ns))


def _transform(kit: MessageKit, ns: int, parent: str, child: str, x: float, y: float, z: float, yaw: float):
    return kit.TransformStamped(
        header=header(kit, ns, parent), child_frame_id=child,
        transform=kit.Transform(translation=kit.Vector3(x=float(x), y=float(y), z=float(z)), rotation=_quat(kit, yaw)))


def robot_transforms(kit: MessageKit, ns: int, robot: str, x: float, y: float, yaw: float) -> list:
    """The three transforms of one robot (see the module doc)."""
    return [_transform(kit, ns, WORLD_FRAME, odom_frame(robot), 0.0, 0.0, 0.0, 0.0),
            _transform(kit, ns, odom_frame(robot), base_frame(robot), x, y, 0.0, yaw),
            _transform(kit, ns, base_frame(robot), scan_frame(robot), 0.0, 0.0, BURGER_SCAN_Z_M, 0.0)]


def tf_message(kit: MessageKit, transforms: list):
    return kit.TFMessage(transforms=transforms)
