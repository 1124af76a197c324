"""rclpy for the bridge processes: import with a clear error, one node in its own context, QoS.

Only the ROS 2 bridge processes import this (`services/ros2_bridge.py`, `services/ros2_drive.py`,
the ROS 2 bench): agents and `hnrn_core` never load rclpy (~0.3 s to import, ~68 MB, 18 threads).

rclpy is initialised without its signal handlers: the process's own SIGINT/SIGTERM handling
(`services.transport.stop_on_signals`) stops it, and `RosNode.close` shuts down in the order
rclpy needs (executor, node, context; a context shut down while `spin` still runs in another
thread aborts the process).
"""

from __future__ import annotations

import threading
from array import array

import numpy as np

from hnrn_core.errors import UserError
from services.ros2_msgs import MessageKit

INSTALL_HINT = "install the ros2 extra: pip install -e '.[ros2]'"


def import_rclpy():
    """rclpy, or a UserError saying how to get it."""
    try:
        import rclpy  # noqa: F401
        import rclpy.executors  # noqa: F401
        import rclpy.qos  # noqa: F401
    except ImportError as exc:
        missing = getattr(exc, "name", None) or str(exc)
        if "librcl" in str(exc) or ".so" in str(exc):
            raise UserError(f"rclpy cannot load its libraries ({exc}): run Python without -S/-I (the ROS 2 wheels "
                            f"set LD_LIBRARY_PATH at start-up), or {INSTALL_HINT}") from None
        raise UserError(f"ROS 2 is not installed ({missing} missing): {INSTALL_HINT}") from None
    return rclpy


def rclpy_kit() -> MessageKit:
    """The fleet's message classes from rclpy's generated packages (tf2_msgs where installed)."""
    import_rclpy()
    try:
        from builtin_interfaces.msg import Time
        from geometry_msgs.msg import (Point, Pose, PoseStamped, PoseWithCovariance, Quaternion, Transform,
                                       TransformStamped, Twist, TwistStamped, TwistWithCovariance, Vector3)
        from nav_msgs.msg import Odometry
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import LaserScan
        from std_msgs.msg import Header
    except ImportError as exc:
        raise UserError(f"a ROS 2 message package is missing ({exc.name}): {INSTALL_HINT}") from None
    try:
        from tf2_msgs.msg import TFMessage
    except ImportError:
        TFMessage = None

    def f32(values):
        a = array("f")
        a.frombytes(np.ascontiguousarray(values, dtype=np.float32).tobytes())
        return a

    return MessageKit(Time=Time, Header=Header, LaserScan=LaserScan, Odometry=Odometry,
                      PoseWithCovariance=PoseWithCovariance, TwistWithCovariance=TwistWithCovariance, Pose=Pose,
                      Point=Point, Quaternion=Quaternion, Twist=Twist, Vector3=Vector3, PoseStamped=PoseStamped,
                      TwistStamped=TwistStamped, Clock=Clock, TransformStamped=TransformStamped, Transform=Transform,
                      TFMessage=TFMessage, f32=f32, f64=lambda v: np.ascontiguousarray(v, dtype=np.float64))


def qos(kind: str):
    """QoS by use: `sensor` (best effort, keep last 5: scans, as drivers publish them), `reliable`
    (keep last 10: odometry, commands, goals, as TurtleBot3's nodes use), `clock` (reliable, keep
    last 1: matches `use_sim_time` nodes' best-effort depth-1 subscription), `tf` (reliable, 100)."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

    if kind == "sensor":
        return qos_profile_sensor_data
    if kind == "reliable":
        return QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    if kind == "clock":
        return QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
    if kind == "tf":
        return QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    raise ValueError(f"unknown QoS kind {kind!r}")


class RosNode:
    """One rclpy node in a context of its own, spun in a daemon thread when it has callbacks."""

    def __init__(self, name: str, spin: bool = True):
        rclpy = import_rclpy()
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        self.rclpy = rclpy
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = None
        if spin:
            self._thread = threading.Thread(target=self._spin, name=f"rclpy-{name}", daemon=True)
            self._thread.start()

    def _spin(self) -> None:
        from rclpy.executors import ExternalShutdownException

        try:
            self.executor.spin()
        except (ExternalShutdownException, RuntimeError):
            pass

    def close(self) -> None:
        try:
            self.executor.shutdown(timeout_sec=2.0)
        except Exception:  # noqa: BLE001 - closing whatever is left
            pass
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        try:
            self.node.destroy_node()
        finally:
            self.rclpy.try_shutdown(context=self.context)
