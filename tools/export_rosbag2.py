"""A recording (MCAP of Zenoh messages, `hnrn launch --record`) as a rosbag2 folder.

The folder (`metadata.yaml` + one `.mcap`, rosbag2 format 9, CDR, ROS 2 Jazzy types) is what
`ros2 bag record` writes, so `ros2 bag info OUT/` and `ros2 bag play OUT/ --clock` read it. It
holds the topics of the live bridge (`services/ros2_msgs.py`, the same builders): per robot
`/<robot>/scan`, `/<robot>/odom`, `/<robot>/goal_pose` (when it changes), `/<robot>/cmd_vel`,
then `/clock` and `/tf`. Bag timestamps are the simulation time (every header's stamp), so a
recording played with `--clock` runs at the simulation's 10 Hz whatever pace it was recorded at.

Written with rosbags (pure Python, byte-for-byte rclpy's CDR), so no ROS 2 installation is needed.
"""

from __future__ import annotations

from pathlib import Path

from hnrn_core.errors import UserError
from services import messages as msg
from services import ros2_msgs as rm
from services.ros2_convert import POLICY_RANGE_MIN_M

INSTALL_HINT = "install the ros2 extra: pip install -e '.[ros2]'"


def rosbags_kit():
    """(typestore, MessageKit) of ROS 2 Jazzy's types from rosbags."""
    import numpy as np

    try:
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise UserError(f"rosbags is not installed: {INSTALL_HINT}") from None
    ts = get_typestore(Stores.ROS2_JAZZY)
    T = ts.types
    kit = rm.MessageKit(
        Time=T["builtin_interfaces/msg/Time"], Header=T["std_msgs/msg/Header"], LaserScan=T["sensor_msgs/msg/LaserScan"],
        Odometry=T["nav_msgs/msg/Odometry"], PoseWithCovariance=T["geometry_msgs/msg/PoseWithCovariance"],
        TwistWithCovariance=T["geometry_msgs/msg/TwistWithCovariance"], Pose=T["geometry_msgs/msg/Pose"],
        Point=T["geometry_msgs/msg/Point"], Quaternion=T["geometry_msgs/msg/Quaternion"], Twist=T["geometry_msgs/msg/Twist"],
        Vector3=T["geometry_msgs/msg/Vector3"], PoseStamped=T["geometry_msgs/msg/PoseStamped"],
        TwistStamped=T["geometry_msgs/msg/TwistStamped"], Clock=T["rosgraph_msgs/msg/Clock"],
        TransformStamped=T["geometry_msgs/msg/TransformStamped"], Transform=T["geometry_msgs/msg/Transform"],
        TFMessage=T["tf2_msgs/msg/TFMessage"],
        f32=lambda v: np.ascontiguousarray(v, dtype=np.float32), f64=lambda v: np.ascontiguousarray(v, dtype=np.float64))
    return ts, kit


def _messages(path: Path):
    """(key, data) of every message in log-time order."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        try:
            for _, channel, message in make_reader(f).iter_messages(log_time_order=True):
                yield channel.topic, message.data
        except (McapError, EOFError, ValueError) as exc:
            raise UserError(f"{path} cannot be read ({type(exc).__name__}: {exc}): if its recorder was killed, "
                            f"repair it first: hnrn replay {path} --recover --output FIXED.mcap") from None


def _worlds(path: Path) -> list[str]:
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    keys = [c.topic for c in summary.channels.values()] if summary else []
    return sorted({k.split("/")[1] for k in keys if k.startswith("hnrn/") and k.count("/") >= 2})


def export(recording: str, out: str, world: str | None = None) -> dict:
    """Write the rosbag2 folder `out`; returns {topic: message count}."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    src, dst = Path(recording), Path(out)
    if not src.is_file():
        raise UserError(f"{src} not found: pass a recording made with `hnrn launch --record RUN.mcap`")
    if dst.exists():
        raise UserError(f"{dst} exists: rosbag2 writes a new folder, pass a path that does not exist yet")
    worlds = _worlds(src)
    if world is None:
        if len(worlds) > 1:
            raise UserError(f"{src} holds worlds {', '.join(worlds)}: pick one with --world")
        world = worlds[0] if worlds else "w0"
    ts, kit = rosbags_kit()
    counts: dict[str, int] = {}
    goals: dict[str, tuple] = {}
    with Writer(dst, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns: dict[str, object] = {}

        def write(topic: str, kind: str, message, stamp: int) -> None:
            conn = conns.get(topic)
            if conn is None:
                conn = conns[topic] = writer.add_connection(topic, rm.TYPES[kind], typestore=ts)
            writer.write(conn, int(stamp), ts.serialize_cdr(message, rm.TYPES[kind]))
            counts[topic] = counts.get(topic, 0) + 1

        for key, data in _messages(src):
            try:
                w, robot, name = msg.parse_key(key)
            except msg.DecodeError:
                continue
            if w != world:
                continue
            try:
                if name == "state" and robot:
                    s = msg.decode_state(data, key, robot=robot)
                    t = s.stamp_ns
                    if s.ranges is not None:
                        write(rm.topic(robot, "scan"), "scan",
                              rm.laser_scan(kit, t, robot, s.ranges, POLICY_RANGE_MIN_M, s.range_max_m), t)
                    write(rm.topic(robot, "odom"), "odom", rm.odometry(kit, t, robot, s.x, s.y, s.yaw, s.v_mps, s.w_rps), t)
                    if goals.get(robot) != (s.goal_x, s.goal_y):
                        goals[robot] = (s.goal_x, s.goal_y)
                        write(rm.topic(robot, "goal_pose"), "goal_pose", rm.goal_pose(kit, t, robot, s.goal_x, s.goal_y), t)
                    write("/tf", "tf", rm.tf_message(kit, rm.robot_transforms(kit, t, robot, s.x, s.y, s.yaw)), t)
                elif name == "cmd_vel" and robot:
                    c = msg.decode_cmd_vel(data, key, robot=robot)
                    write(rm.topic(robot, "cmd_vel"), "cmd_vel", rm.twist_stamped(kit, c.stamp_ns, robot, c.v_mps, c.w_rps),
                          c.stamp_ns)
                elif name == "clock" and robot is None:
                    c = msg.decode_clock(data, key)
                    write("/clock", "clock", rm.clock(kit, c.stamp_ns), c.stamp_ns)
            except msg.DecodeError:
                counts["rejected"] = counts.get("rejected", 0) + 1
    if not any(k.endswith("/scan") for k in counts):
        raise UserError(f"{src} has no robot states of world {world}: was it recorded with `hnrn launch --record`?")
    return counts
