#!/usr/bin/env python3
"""/tf for the HNRN fleet from its odometry, for a machine with a full ROS 2 installation.

The fleet bridge (`hnrn launch --ros2`) publishes /tf only where `tf2_msgs` imports, which the
ROS 2 pip wheels do not provide. RViz needs /tf to draw scans and several robots together. Run
this next to RViz (it needs only rclpy, nav_msgs, geometry_msgs and tf2_msgs, which every ROS 2
desktop install has; nothing of HNRN):

    python3 odom_to_tf.py --robots 8            # robot0 .. robot7
    rviz2 --ros-args -p use_sim_time:=true      # fixed frame: world

For every `/robotN/odom` it publishes on /tf what the bridge would: `world` -> `robotN/odom`
(identity: each robot's odometry is the simulation's pose), `robotN/odom` -> `robotN/base_footprint`
(the odometry's pose), `robotN/base_footprint` -> `robotN/base_scan` (0.172 m up), stamped with
the odometry's (simulation) time.
"""

from __future__ import annotations

import argparse

SCAN_Z_M = 0.172


def transforms(odom, robot: str, TransformStamped) -> list:
    """The three transforms of one robot for one Odometry message."""
    out = []
    for parent, child, pose in (("world", f"{robot}/odom", None),
                                (f"{robot}/odom", f"{robot}/base_footprint", odom.pose.pose),
                                (f"{robot}/base_footprint", f"{robot}/base_scan", None)):
        t = TransformStamped()
        t.header.stamp = odom.header.stamp
        t.header.frame_id, t.child_frame_id = parent, child
        if pose is not None:
            t.transform.translation.x, t.transform.translation.y = pose.position.x, pose.position.y
            t.transform.rotation = pose.orientation
        else:
            t.transform.rotation.w = 1.0
            if child.endswith("/base_scan"):
                t.transform.translation.z = SCAN_Z_M
        out.append(t)
    return out


def main() -> None:
    import rclpy
    from geometry_msgs.msg import TransformStamped
    from nav_msgs.msg import Odometry
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from tf2_msgs.msg import TFMessage

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--robots", type=int, required=True, help="robots robot0 .. robotN-1")
    args = p.parse_args()
    rclpy.init()
    node = rclpy.create_node("hnrn_odom_to_tf")
    pub = node.create_publisher(TFMessage, "/tf", QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    for i in range(args.robots):
        robot = f"robot{i}"
        node.create_subscription(Odometry, f"/{robot}/odom",
                                 lambda m, r=robot: pub.publish(TFMessage(transforms=transforms(m, r, TransformStamped))),
                                 QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    try:
        rclpy.spin(node)
    except KeyboardInterrupt:
        pass


if __name__ == "__main__":
    main()
