"""A stand-in TurtleBot3 Burger for tests: one rclpy node simulating the robot in a room.

It behaves as the real robot's drivers do: an LDS-01 scan at 5 Hz on /NS/scan (360 beams from
angle 0 counter-clockwise, 0.12-3.5 m, 0.0 for no return, best effort), odometry at 25 Hz on
/NS/odom (NS/odom -> NS/base_footprint, reliable), and a reliable /NS/cmd_vel subscription of
either type (TwistStamped as on Jazzy, Twist as on Humble), its commands clipped to the Burger's
limits (0.22 m/s, 2.84 rad/s) and integrated at 50 Hz. The room is a square with walls and
round obstacles; touching one is a collision (the robot stops and `collided` is set). Every
command it gets is kept with its arrival time, for the tests' assertions."""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field

import numpy as np

V_MAX, W_MAX, RADIUS = 0.22, 2.84, 0.105
RANGE_MIN, RANGE_MAX = 0.12, 3.5


@dataclass
class Room:
    half_m: float = 2.0
    """Walls at x, y = +-half_m."""
    circles: list = field(default_factory=lambda: [(0.8, 0.1, 0.15), (-1.0, 1.0, 0.2), (0.5, -1.2, 0.25)])
    """(x, y, radius) of round obstacles."""

    def ranges(self, x: float, y: float, yaw: float, n: int = 360) -> np.ndarray:
        """Distance to the first wall or obstacle along each of `n` beams (inf: none)."""
        a = yaw + 2 * math.pi * np.arange(n) / n
        dx, dy = np.cos(a), np.sin(a)
        h = self.half_m
        with np.errstate(divide="ignore", invalid="ignore"):
            tx = np.where(dx > 0, (h - x) / dx, np.where(dx < 0, (-h - x) / dx, np.inf))
            ty = np.where(dy > 0, (h - y) / dy, np.where(dy < 0, (-h - y) / dy, np.inf))
        best = np.minimum(tx, ty)
        for cx, cy, r in self.circles:
            ox, oy = x - cx, y - cy
            b = ox * dx + oy * dy
            c = ox * ox + oy * oy - r * r
            disc = b * b - c
            t = -b - np.sqrt(np.maximum(disc, 0.0))
            best = np.where((disc >= 0) & (t > 0), np.minimum(best, t), best)
        return best

    def clearance(self, x: float, y: float) -> float:
        """Distance from the robot's edge to the nearest wall or obstacle."""
        d = self.half_m - max(abs(x), abs(y))
        for cx, cy, r in self.circles:
            d = min(d, math.hypot(x - cx, y - cy) - r)
        return d - RADIUS


class StandInTurtleBot3:
    def __init__(self, node, ns: str, cmd_type: str = "TwistStamped", pose=(0.0, 0.0, 0.0), room: Room | None = None,
                 scan_hz: float = 5.0):
        from geometry_msgs.msg import Twist, TwistStamped
        from nav_msgs.msg import Odometry
        from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
        from sensor_msgs.msg import LaserScan

        self.node, self.ns, self.cmd_type = node, ns, cmd_type
        self.room = room or Room()
        self.x, self.y, self.yaw = pose
        self.v = self.w = 0.0
        self.cmd = (0.0, 0.0)
        self.collided = False
        self.commands: list[tuple[float, float, float]] = []  # (monotonic s, v, w) as received
        self.path_m = 0.0
        self.track: list[tuple[float, float]] = []  # (x, y) after each physics step
        self._lock = threading.Lock()
        self._LaserScan, self._Odometry = LaserScan, Odometry
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.scan_pub = node.create_publisher(LaserScan, f"/{ns}/scan", qos_profile_sensor_data)
        self.odom_pub = node.create_publisher(Odometry, f"/{ns}/odom", reliable)
        cls = TwistStamped if cmd_type == "TwistStamped" else Twist
        self.cmd_sub = node.create_subscription(cls, f"/{ns}/cmd_vel", self._on_cmd, reliable)
        self._last = time.monotonic()
        self.timers = [node.create_timer(0.02, self._physics), node.create_timer(0.04, self._odom),
                       node.create_timer(1.0 / scan_hz, self._scan)]

    def _on_cmd(self, m) -> None:
        t = m.twist if self.cmd_type == "TwistStamped" else m
        with self._lock:
            self.commands.append((time.monotonic(), t.linear.x, t.angular.z))
            self.cmd = (max(-V_MAX, min(V_MAX, t.linear.x)), max(-W_MAX, min(W_MAX, t.angular.z)))

    def _physics(self) -> None:
        now = time.monotonic()
        dt, self._last = now - self._last, now
        with self._lock:
            if self.collided:
                self.v = self.w = 0.0
                return
            self.v, self.w = self.cmd
            nx = self.x + self.v * dt * math.cos(self.yaw)
            ny = self.y + self.v * dt * math.sin(self.yaw)
            self.path_m += math.hypot(nx - self.x, ny - self.y)
            self.x, self.y = nx, ny
            self.track.append((nx, ny))
            self.yaw = math.remainder(self.yaw + self.w * dt, 2 * math.pi)
            if self.room.clearance(self.x, self.y) < 0.0:
                self.collided = True

    def _stamp(self, header, frame: str) -> None:
        ns = time.time_ns()
        header.stamp.sec, header.stamp.nanosec = ns // 10**9, ns % 10**9
        header.frame_id = frame

    def _odom(self) -> None:
        m = self._Odometry()
        self._stamp(m.header, f"{self.ns}/odom")
        m.child_frame_id = f"{self.ns}/base_footprint"
        with self._lock:
            m.pose.pose.position.x, m.pose.pose.position.y = self.x, self.y
            m.pose.pose.orientation.z, m.pose.pose.orientation.w = math.sin(self.yaw / 2), math.cos(self.yaw / 2)
            m.twist.twist.linear.x, m.twist.twist.angular.z = self.v, self.w
        self.odom_pub.publish(m)

    def _scan(self) -> None:
        with self._lock:
            r = self.room.ranges(self.x, self.y, self.yaw)
        r = np.where((r > RANGE_MAX) | (r < RANGE_MIN), 0.0, r).astype(np.float32)  # LDS-01: 0.0 = no return
        m = self._LaserScan()
        self._stamp(m.header, f"{self.ns}/base_scan")
        m.angle_min, m.angle_increment = 0.0, 2 * math.pi / 360
        m.angle_max = m.angle_increment * 359
        m.range_min, m.range_max = RANGE_MIN, RANGE_MAX
        m.scan_time = 0.2
        m.ranges = r.tolist()
        self.scan_pub.publish(m)

    def pose(self) -> tuple[float, float, float]:
        with self._lock:
            return self.x, self.y, self.yaw
