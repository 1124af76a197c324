"""rclpy for the bridge processes: import with a clear error, one node in its own context, QoS.

Only the ROS 2 bridge processes import this (`services/ros2_bridge.py`, `services/ros2_drive.py`,
the ROS 2 bench): agents and `hnrn_core` never load rclpy (~0.3 s to import, ~68 MB, 18 threads).

rclpy is initialised without its signal handlers: the process's own SIGINT/SIGTERM handling
(`services.transport.stop_on_signals`) stops it, and `RosNode.close` shuts down in the order
rclpy needs (the subscription loop, node, context; a context shut down while a wait still runs
in another thread aborts the process).
"""

from __future__ import annotations

import threading
from array import array

import numpy as np

from hnrn_core.errors import UserError
from services import ros2_cdr as cdr
from services import ros2_convert as rc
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


def scan_fields(data: bytes):
    """A LaserScan's `ros2_cdr.ScanFields` from its serialized bytes (rclpy reads any encapsulation
    but plain CDR); ValueError when it is malformed."""
    m = cdr.read_laser_scan(data)
    if m is not None:
        return m
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import LaserScan

    s = deserialize_message(data, LaserScan)
    return cdr.ScanFields(s.header.stamp.sec * 1_000_000_000 + s.header.stamp.nanosec, s.angle_min,
                          s.angle_increment, s.range_min, s.range_max, np.asarray(s.ranges, np.float32))


def odometry_fields(data: bytes) -> tuple:
    """An Odometry's (x, y, qx, qy, qz, qw, linear x, angular z) from its serialized bytes, as
    `scan_fields` does."""
    o = cdr.read_odometry(data)
    if o is not None:
        return o
    from nav_msgs.msg import Odometry
    from rclpy.serialization import deserialize_message

    m = deserialize_message(data, Odometry)
    p, q, t = m.pose.pose.position, m.pose.pose.orientation, m.twist.twist
    return p.x, p.y, q.x, q.y, q.z, q.w, t.linear.x, t.angular.z


def read_scan(data: bytes) -> tuple[np.ndarray, int]:
    """A LaserScan's serialized bytes as the policy's ranges (`rc.policy_scan`) and the scan's
    stamp in ns; ValueError when the message is malformed or its beams cannot be placed."""
    m = scan_fields(data)
    return rc.policy_scan(m.ranges, m.angle_min, m.angle_increment, m.range_min, m.range_max), m.stamp_ns


def read_odometry(data: bytes, received_s: float) -> tuple:
    """An Odometry's serialized bytes as (received_s, (x, y, yaw), v, w), what `rc.pose_at`
    takes; ValueError when the message is malformed."""
    x, y, qx, qy, qz, qw, v, w = odometry_fields(data)
    return received_s, (x, y, rc.yaw_of(qx, qy, qz, qw)), v, w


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
    """One rclpy node in a context of its own; `spin_subscriptions` runs its subscription
    callbacks in a daemon thread (`SubscriptionLoop`). The node serves no parameter services:
    nothing here would answer them."""

    def __init__(self, name: str):
        rclpy = import_rclpy()
        from rclpy.signals import SignalHandlerOptions

        self.rclpy = rclpy
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(name, context=self.context, start_parameter_services=False)
        self._loop = None
        self._thread = None

    def spin_subscriptions(self) -> None:
        """Call the subscriptions' callbacks from now on (create every subscription first)."""
        self._loop = SubscriptionLoop(self.node, self.context)
        self._thread = threading.Thread(target=self._loop.run, name=f"rclpy-{self.node.get_name()}", daemon=True)
        self._thread.start()

    def close(self) -> None:
        if self._loop is not None:
            self._loop.stop()
            self._thread.join(timeout=2.0)
            if not self._thread.is_alive():
                self._loop.destroy()
        try:
            self.node.destroy_node()
        finally:
            self.rclpy.try_shutdown(context=self.context)


class SubscriptionLoop:
    """rcl's wait on a fixed set of subscriptions, then each ready one's message to its callback.

    Why not rclpy's SingleThreadedExecutor: before every wait it rebuilds its wait set in Python
    from all of the node's entities (tasks, callback groups, one context manager per handle),
    ~0.6 ms of CPU per message on cold caches. In `hnrn drive` that would be on the scan ->
    cmd_vel path, in the time the agent process and the reply need the CPU; this loop's own work
    per message is a few C calls. (rclpy's experimental EventsExecutor blocks a publish from
    another thread while it spins, and the bridge publishes from Zenoh's.) It serves subscriptions only (no timers, services or clients), and
    the set is the node's subscriptions when the loop is made."""

    def __init__(self, node, context):
        from rclpy.guard_condition import GuardCondition
        from rclpy.impl.implementation_singleton import rclpy_implementation

        self._rclpy = rclpy_implementation
        self.context = context
        self.subs = list(node.subscriptions)
        self._wake = GuardCondition(None, None, context=context)
        self._destroyed = False
        context.on_shutdown(self.stop)
        self._stopping = False
        self.errors = 0
        """Callbacks that raised (each printed; the loop goes on)."""

    def stop(self) -> None:
        self._stopping = True
        if not self._destroyed:
            self._wake.trigger()

    def destroy(self) -> None:
        """After `run` returned."""
        self._destroyed = True
        self._wake.destroy()

    def run(self) -> None:
        import sys
        import traceback
        from contextlib import ExitStack

        subs = [(s.handle, s.msg_type, s.raw, s.callback) for s in self.subs]
        with ExitStack() as held:  # the handles stay valid while the loop runs (`close` stops it first)
            for handle, *_ in subs:
                held.enter_context(handle)
            held.enter_context(self._wake.handle)
            held.enter_context(self.context.handle)
            wait_set = self._rclpy.WaitSet(len(subs), 1, 0, 0, 0, 0, self.context.handle)
            while not self._stopping and self.context.ok():
                wait_set.clear_entities()
                for handle, *_ in subs:
                    wait_set.add_subscription(handle)
                wait_set.add_guard_condition(self._wake.handle)
                wait_set.wait(-1)
                if self._stopping:
                    return
                ready = wait_set.get_ready_entities("subscription")
                for handle, msg_type, raw, callback in subs:
                    if handle.pointer not in ready:
                        continue
                    taken = handle.take_message(msg_type, raw)
                    if taken is None:
                        continue
                    try:
                        callback(taken[0])
                    except Exception:  # noqa: BLE001 - one bad message must not end the robot's input
                        self.errors += 1
                        traceback.print_exc(file=sys.stderr)
