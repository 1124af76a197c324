"""An HNRN agent driving a ROS 2 robot: the bridge behind `hnrn drive --ros2`.

Processes: this one (the bridge: one rclpy node and a Zenoh peer session that the agent connects
to, on tcp/127.0.0.1:<free port>) and one agent, `python -m services.main agent` exactly as `hnrn launch`
starts it (the same policy, the same messages). The bridge turns the robot's `/NS/scan` and
`/NS/odom` into the agent's `state` (world `ros2`, robot `robot0`) and the agent's `cmd_vel`
into the robot's `/NS/cmd_vel`.

- Scans as drivers send them: `services.ros2_convert.clean_ranges` (LDS-01's 0.0, REP 117's
  inf/nan) and `resample` (any beam count, angle range or direction to the policy's 360 beams).
- Timing: the policy runs at its trained period, 10 Hz, on a timer. The LDS-01 sends 5 scans a
  second, so each step takes the latest scan re-projected (`reproject`) to the pose odometry
  gives now (the last odometry propagated by its own twist to the step's time): what the laser
  would show from where the robot is. `step_on="scan"` instead steps once per scan (for lasers
  at 10 Hz or more; the bench uses it to time scan -> cmd_vel). Each scan's state goes out from
  the scan's own callback, each command from the Zenoh callback that brings it; the checks
  below run after the command is out.
- Commands: TwistStamped or Twist, as the robot's own `/NS/cmd_vel` subscription says
  (`cmd_vel_type` overrides), scaled as one to the robot's limits (`scale_command`; TurtleBot3
  Burger 0.22 m/s, 2.84 rad/s), stamped with the time of the scan they answer.
- Zero velocity: on arrival (within `tolerance_m` of the goal), while the scan or odometry is
  older than `stale_s` (driving resumes when both are fresh), when no command came for
  `cmd_stale_s`, when the agent process dies (its liveliness token goes: the watchdog stops the
  robot from the Zenoh callback, within milliseconds), on timeout and on SIGINT/SIGTERM.
- The goal: `goal` or the robot's `/NS/goal_pose` (RViz's "2D Goal Pose"), in the odometry
  frame; a new goal pose starts a new episode for the agent.
"""

from __future__ import annotations

import gc
import json
import math
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from deploy.supervisor import child_env, stop_process_group
from hnrn_core.errors import UserError
from services import messages as msg
from services import ros2_cdr as cdr
from services import ros2_convert as rc
from services.ros2_node import read_odometry, read_scan
from services.transport import ZenohConfig, free_port, open_session, stop_on_signals

WORLD, AGENT_ROBOT = "ros2", "robot0"
CMD_TYPES = ("TwistStamped", "Twist")
EXIT_ARRIVED, EXIT_TIMEOUT, EXIT_AGENT_DIED, EXIT_INTERRUPTED = 0, 1, 3, 130
AGENT_EXIT_S = 5.0
"""How long the drive waits for its agent to exit after SIGTERM (the supervisor's stop: then a
stack dump into the agent's log, then SIGKILL)."""
_NS = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*$")


@dataclass
class DriveConfig:
    robot: str
    """The robot's ROS namespace (`/<robot>/scan`, ...); "" or "/" for a robot without one."""
    goal: tuple[float, float] | None = None
    """In the odometry frame; None: wait for /<robot>/goal_pose."""
    v_max_mps: float = rc.BURGER_V_MAX_MPS
    w_max_rps: float = rc.BURGER_W_MAX_RPS
    radius_m: float = rc.BURGER_RADIUS_M
    tolerance_m: float = 0.3
    """Arrived within this distance of the goal (the policy's training threshold)."""
    timeout_s: float = 120.0
    """The whole run, start-up included: then zero velocity and exit code 1."""
    cmd_vel_type: str = "auto"
    stale_s: float = 0.5
    cmd_stale_s: float = 0.3
    startup_timeout_s: float = 30.0
    """For the robot's topics, its cmd_vel subscriber and the agent to appear."""
    step_on: str = "timer"
    """timer: 10 Hz with the latest scan re-projected; scan: one step per scan."""
    policy: str = "hnrn"
    policy_options: dict = field(default_factory=dict)
    log_dir: str | None = None
    progress_every_s: float | None = 2.0
    """Print the distance to go this often (None: quiet)."""


@dataclass
class DriveResult:
    result: str
    """arrived, timeout, agent_died or interrupted."""
    robot: str
    goal: list | None
    final_pose: list | None
    distance_m: float | None
    elapsed_s: float
    steps: int
    commands: int
    scans: int
    """Scans received while driving (start-up's are not counted: steps per scan is then the rate ratio)."""
    stale_stops: int
    cmd_vel_type: str | None
    agent_pid: int | None
    agent_log: str
    agent_policy_us_p50: float | None = None
    """The median time the agent's policy took per command (each command reports it)."""
    agent_round_trip_us_p50: float | None = None
    """The median time from a state's put to its command's arrival (Zenoh both ways + the agent)."""
    agent_exit_code: int | None = None
    """0: the agent exited cleanly; negative: the signal that ended it (-9: still there AGENT_EXIT_S
    after SIGTERM, its stack dumped into its log first)."""
    agent_exit_s: float | None = None  # from the drive's SIGTERM to the agent's exit (0: it had ended)

    @property
    def exit_code(self) -> int:
        return {"arrived": EXIT_ARRIVED, "timeout": EXIT_TIMEOUT, "agent_died": EXIT_AGENT_DIED}.get(
            self.result, EXIT_INTERRUPTED)


def check_config(cfg: DriveConfig) -> None:
    cfg.robot = cfg.robot.strip("/")
    if cfg.robot and not _NS.match(cfg.robot):
        raise UserError(f"--robot {cfg.robot!r} is not a ROS namespace: use e.g. tb3 or robot1 (letters, digits, _), "
                        f"or / for a robot without one")
    for name, value in (("--v-max", cfg.v_max_mps), ("--w-max", cfg.w_max_rps), ("--timeout", cfg.timeout_s),
                        ("--tolerance", cfg.tolerance_m), ("--radius", cfg.radius_m)):
        if not (math.isfinite(value) and value > 0):
            raise UserError(f"{name} must be a positive number, got {value}")
    if cfg.goal is not None and not all(math.isfinite(g) for g in cfg.goal):
        raise UserError(f"--goal must be two finite numbers, got {cfg.goal}")
    if cfg.cmd_vel_type not in ("auto", *CMD_TYPES):
        raise UserError(f"--cmd-vel-type {cfg.cmd_vel_type!r}: use auto, TwistStamped or Twist")
    if cfg.step_on not in ("timer", "scan"):
        raise UserError(f"step_on {cfg.step_on!r}: use timer or scan")


def state_values(step: int, episode: int, pose, v_mps: float, w_rps: float, goal, radius_m: float,
                 ranges: np.ndarray) -> tuple:
    """The agent's RobotState for one step, its field values in declaration order (what
    `msg.encode_state_values` and `msg.RobotState` take): the robot always active, never final."""
    return (msg.stamp_ns(step, rc.POLICY_DT_S), step, episode, AGENT_ROBOT, pose[0], pose[1], pose[2], float(v_mps),
            float(w_rps), goal[0], goal[1], radius_m, msg.STATUS_ACTIVE, rc.POLICY_RANGE_MAX_M, False, 0, 0.0, 0.0,
            np.ascontiguousarray(ranges, dtype=np.float64))


class DriveBridge:
    """The ROS 2 side and the Zenoh side of one robot (see the module doc)."""

    def __init__(self, cfg: DriveConfig, ros, session, stop: threading.Event):
        import zenoh
        from geometry_msgs.msg import PoseStamped
        from nav_msgs.msg import Odometry
        from sensor_msgs.msg import LaserScan

        from services.ros2_node import qos

        self.cfg = cfg
        self.ros = ros
        self.node = ros.node
        self.session = session
        self.stop = stop
        self._lock = threading.Lock()
        self.halts: set[str] = {"starting"}
        """Reasons the robot must stand still; a command goes out only when there are none."""
        self.scan = None  # (received monotonic s, 360 cleaned ranges, pose at the scan, stamp ns)
        self.odom = None  # (received monotonic s, (x, y, yaw), v, w)
        self.goal = cfg.goal
        self.episode, self.step = 0, 0
        self.scans = self.commands = self.stale_stops = 0
        self.compute_us: list[int] = []
        self.agent_rtt_ns: list[int] = []
        self._sent_ns: dict[int, int] = {}  # step -> when its state was put (perf_counter ns)
        self.last_cmd_at = None
        self.agent_alive = False
        self.agent_gone = threading.Event()
        self.cmd_pub = None
        self.cmd_type = None if cfg.cmd_vel_type == "auto" else cfg.cmd_vel_type
        self._scan_stamps: dict[int, int] = {}  # step -> the stamp of the scan it used
        self._step_event = threading.Event()
        self.stepping = False
        """True while the drive runs (after start-up, until arrival or a stop): its scans are counted, and with
        step_on "scan" they step the agent themselves."""
        ns = cfg.robot
        self.topics = {t: f"/{ns}/{t}" if ns else f"/{t}" for t in ("scan", "odom", "cmd_vel", "goal_pose")}
        # Both as CDR bytes, read by `services.ros2_cdr` (rclpy's own message objects cost more)
        self.node.create_subscription(LaserScan, self.topics["scan"], self._on_scan, qos("sensor"), raw=True)
        self.node.create_subscription(Odometry, self.topics["odom"], self._on_odom, qos("sensor"), raw=True)
        self.node.create_subscription(PoseStamped, self.topics["goal_pose"], self._on_goal, qos("reliable"))
        ros.spin_subscriptions()
        enc = zenoh.Encoding(msg.MESSAGE_TYPES["state"].zenoh_encoding)
        self.state_pub = session.declare_publisher(msg.robot_key(WORLD, AGENT_ROBOT, "state"), encoding=enc,
                                                   congestion_control=zenoh.CongestionControl.BLOCK, express=True)
        self.zsubs = [
            session.declare_subscriber(msg.robot_key(WORLD, AGENT_ROBOT, "cmd_vel"), self._on_cmd),
            session.liveliness().declare_subscriber(msg.alive_key(WORLD, AGENT_ROBOT), self._on_alive, history=True),
        ]

    # -- the robot's topics (the subscription loop's thread, services/ros2_node.py) ----------------
    def _on_scan(self, data: bytes) -> None:
        now = time.monotonic()
        try:
            r, stamp = read_scan(data)
        except ValueError as exc:
            print(f"hnrn drive: scan ignored: {exc}", file=sys.stderr)
            return
        odom = self.odom
        pose = rc.pose_at(*odom, now) if odom is not None else None
        self.scan = (now, r, pose, stamp)
        if self.stepping:
            self.scans += 1
        if self.cfg.step_on == "scan" and self.stepping and not self.halts and self.fresh(now):
            self.send_state(now)  # from this callback: no hand-over to another thread on the way

    def _on_odom(self, data: bytes) -> None:
        try:
            self.odom = read_odometry(data, time.monotonic())
        except ValueError as exc:
            print(f"hnrn drive: odometry ignored: {exc}", file=sys.stderr)

    def _on_goal(self, m) -> None:
        goal = (m.pose.position.x, m.pose.position.y)
        if not all(math.isfinite(g) for g in goal):
            return
        with self._lock:
            self.goal = goal
            self.episode += 1  # the agent starts over (its filters reset) for the new goal
            self.step = 0
        print(f"hnrn drive: goal ({goal[0]:.2f}, {goal[1]:.2f}) from {self.topics['goal_pose']} "
              f"(frame {m.header.frame_id or '?'})", file=sys.stderr)

    # -- commands (Zenoh callbacks) -----------------------------------------------------------
    def _on_cmd(self, sample) -> None:
        key = msg.robot_key(WORLD, AGENT_ROBOT, "cmd_vel")
        try:
            c = msg.decode_cmd_vel(sample.payload.to_bytes(), key, robot=AGENT_ROBOT)
        except msg.DecodeError as exc:
            print(f"hnrn drive: command rejected: {exc}", file=sys.stderr)
            return
        with self._lock:
            if c.episode != self.episode or c.step < self.step - 3:
                return  # for another goal, or long overtaken
            v, w = rc.scale_command(c.v_mps, c.w_rps, self.cfg.v_max_mps, self.cfg.w_max_rps)
            if self.halts:
                return
            self._publish(v, w, self._scan_stamps.get(c.step))
            self.last_cmd_at = time.monotonic()
            self.commands += 1
            if len(self.compute_us) < 100_000:
                self.compute_us.append(c.compute_us)
                sent = self._sent_ns.get(c.step)
                if sent is not None:
                    self.agent_rtt_ns.append(time.perf_counter_ns() - sent)
        if self.cfg.step_on == "scan":
            # the main thread's checks once this step's command is out: woken by the scan, they
            # would run (and take the CPU) while the agent computes and its answer comes back
            self._step_event.set()

    def _on_alive(self, sample) -> None:
        import zenoh

        if sample.kind == zenoh.SampleKind.PUT:
            self.agent_alive = True
            return
        self.agent_alive = False
        self.halt("agent")  # the watchdog: the robot stops the moment its agent is gone
        self.agent_gone.set()
        self.stop_wakeup()

    def stop_wakeup(self) -> None:
        self._step_event.set()

    # -- the robot's cmd_vel --------------------------------------------------------------------
    def detect_cmd_type(self) -> str | None:
        """The type the robot's own cmd_vel subscription takes (TwistStamped or Twist), or None."""
        types = {i.topic_type for i in self.node.get_subscriptions_info_by_topic(self.topics["cmd_vel"])}
        for t in CMD_TYPES:
            if f"geometry_msgs/msg/{t}" in types:
                return t
        return None

    def make_cmd_publisher(self, cmd_type: str) -> None:
        from geometry_msgs.msg import Twist, TwistStamped

        from services.ros2_node import qos

        self.cmd_type = cmd_type
        self._cmd_class = TwistStamped if cmd_type == "TwistStamped" else Twist
        self._cmd_frame = f"{self.cfg.robot}/base_footprint" if self.cfg.robot else "base_footprint"
        self.cmd_pub = self.node.create_publisher(self._cmd_class, self.topics["cmd_vel"], qos("reliable"))

    def _publish(self, v: float, w: float, stamp_ns: int | None = None) -> None:
        """The command as CDR bytes (services/ros2_cdr.py: no rclpy message object to build)."""
        if self.cmd_pub is None:
            return
        if self.cmd_type == "TwistStamped":
            ns = stamp_ns if stamp_ns is not None else time.time_ns()
            self.cmd_pub.publish(cdr.twist_stamped(ns, self._cmd_frame, float(v), float(w)))
        else:
            self.cmd_pub.publish(cdr.twist(float(v), float(w)))

    def halt(self, reason: str) -> None:
        """Stand still for `reason` (until `resume(reason)`): a zero command now."""
        with self._lock:
            self.halts.add(reason)
            self._publish(0.0, 0.0)

    def resume(self, reason: str) -> None:
        with self._lock:
            self.halts.discard(reason)

    def flush_zero(self) -> None:
        """The last zero, and wait (briefly) until the robot's reliable subscription has it."""
        self.halt("exit")
        if self.cmd_pub is not None:
            try:
                from rclpy.duration import Duration

                self.cmd_pub.wait_for_all_acked(Duration(seconds=0.5))
            except Exception:  # noqa: BLE001 - best effort on the way out
                pass

    # -- one policy step (main thread) --------------------------------------------------------
    def fresh(self, now: float) -> bool:
        s, o = self.scan, self.odom
        return s is not None and o is not None and now - s[0] <= self.cfg.stale_s and now - o[0] <= self.cfg.stale_s

    def pose_now(self, now: float):
        return rc.pose_at(*self.odom, now) if self.odom is not None else None

    def send_state(self, now: float) -> None:
        at, ranges, scan_pose, scan_stamp = self.scan
        if self.cfg.step_on == "timer":
            pose = self.pose_now(now)
            if scan_pose is not None:
                ranges = rc.reproject(ranges, rc.relative_pose(scan_pose, pose))
        else:  # from the scan's callback, at the scan's `now`: the pose it was given
            pose = scan_pose
        _, _, v, w = self.odom
        with self._lock:
            step, episode, goal = self.step, self.episode, self.goal
            self.step += 1
            self._scan_stamps[step] = scan_stamp
            self._scan_stamps.pop(step - 10, None)
            self._sent_ns.pop(step - 10, None)
        payload = msg.encode_state_values(*state_values(step, episode, pose, v, w, goal, self.cfg.radius_m, ranges))
        self._sent_ns[step] = time.perf_counter_ns()
        self.state_pub.put(payload, attachment=msg.encode_attachment(msg.stamp_ns(step, rc.POLICY_DT_S), step, episode))

    def close(self) -> None:
        for s in self.zsubs:
            s.undeclare()
        self.state_pub.undeclare()


def _spawn_agent(cfg: DriveConfig, endpoint: str, log_path: Path) -> subprocess.Popen:
    from deploy.launch import resolve_policy

    policy, options, warning = resolve_policy(cfg.policy, cfg.policy_options)
    if warning:
        print(f"hnrn drive: {warning}", file=sys.stderr)
    env = child_env()
    with open(log_path, "wb") as log:
        return subprocess.Popen(
            [sys.executable, "-m", "services.main", "agent", "--world", WORLD, "--robot", AGENT_ROBOT, "--policy", policy,
             "--policy-options", json.dumps(options), "--connect", endpoint],
            stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True,
            cwd=str(Path(__file__).resolve().parent.parent))


def drive(cfg: DriveConfig) -> DriveResult:
    from services.ros2_node import RosNode, import_rclpy

    check_config(cfg)
    import_rclpy()
    stop = stop_on_signals()
    t0 = time.monotonic()
    log_dir = Path(cfg.log_dir or tempfile.mkdtemp(prefix="hnrn-drive-"))
    log_dir.mkdir(parents=True, exist_ok=True)
    agent_log = log_dir / "agent.log"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    ros = RosNode(f"hnrn_drive_{cfg.robot.replace('/', '_') or 'root'}")
    agent = None
    bridge = None
    outcome = "interrupted"
    try:
        # A peer, not a router: the agent is its only link, and a peer's put costs less routing
        # (a 3 KB put 130 vs 150-165 us, the round trip 450 vs 500 us, measured on loopback)
        with open_session(ZenohConfig(mode="peer", connect=[], listen=[endpoint], lowlatency=True)) as session:
            bridge = DriveBridge(cfg, ros, session, stop)
            agent = _spawn_agent(cfg, endpoint, agent_log)
            print(f"hnrn drive: agent pid {agent.pid} (log {agent_log}); waiting for {bridge.topics['scan']}, "
                  f"{bridge.topics['odom']} and a subscriber on {bridge.topics['cmd_vel']}", file=sys.stderr, flush=True)
            outcome = _run(cfg, bridge, agent, stop, t0)
            bridge.stepping = False  # the scans of the shutdown (the agent may take seconds to exit) are not the drive's
            bridge.flush_zero()
            bridge.close()
    finally:
        t = time.monotonic()
        if agent is not None and agent.poll() is None:
            stop_process_group(agent, AGENT_EXIT_S)
        exit_s = round(time.monotonic() - t, 3) if agent is not None else None
        ros.close()
    pose = bridge.pose_now(time.monotonic()) if bridge is not None else None
    goal = bridge.goal if bridge is not None else cfg.goal
    dist = math.dist(pose[:2], goal) if pose is not None and goal is not None else None
    return DriveResult(outcome, cfg.robot, list(goal) if goal else None, [round(v, 4) for v in pose] if pose else None,
                       dist, time.monotonic() - t0, bridge.step if bridge else 0, bridge.commands if bridge else 0,
                       bridge.scans if bridge else 0, bridge.stale_stops if bridge else 0,
                       bridge.cmd_type if bridge else None, agent.pid if agent else None, str(agent_log),
                       float(np.median(bridge.compute_us)) if bridge is not None and bridge.compute_us else None,
                       float(np.median(bridge.agent_rtt_ns)) / 1e3 if bridge is not None and bridge.agent_rtt_ns else None,
                       agent.poll() if agent is not None else None, exit_s)


def _run(cfg: DriveConfig, b: DriveBridge, agent: subprocess.Popen, stop: threading.Event, t0: float) -> str:
    period = rc.POLICY_DT_S
    startup_deadline = t0 + min(cfg.startup_timeout_s, cfg.timeout_s)
    # start-up: the agent, the robot's scan and odometry, its cmd_vel subscriber, a goal
    while b.cmd_pub is None or not b.agent_alive or not b.fresh(time.monotonic()) or b.goal is None:
        if stop.wait(0.05):
            return "interrupted"
        if agent.poll() is not None:
            raise UserError(f"the agent process exited with code {agent.returncode} at start: see its log")
        if b.cmd_pub is None:
            found = b.cmd_type or b.detect_cmd_type()
            if found:
                b.make_cmd_publisher(found)
        now = time.monotonic()
        if now > startup_deadline:
            missing = [what for ok, what in (
                (b.scan is not None, f"no scan on {b.topics['scan']}"), (b.odom is not None, f"no odometry on {b.topics['odom']}"),
                (b.cmd_pub is not None, f"no subscriber on {b.topics['cmd_vel']} (or pass --cmd-vel-type)"),
                (b.agent_alive, "the agent did not come up"), (b.goal is not None, f"no goal (pass --goal X Y or publish "
                                                                                   f"{b.topics['goal_pose']})"))
                if not ok]
            if b.goal is None and len(missing) == 1 and now < t0 + cfg.timeout_s:
                continue  # everything is there but the goal: wait for one until the timeout
            if b.goal is None and len(missing) == 1:
                return "timeout"
            domain = os.environ.get("ROS_DOMAIN_ID", "0")
            raise UserError(f"{'; '.join(missing)} after {now - t0:.0f} s (ROS_DOMAIN_ID={domain}): is the robot "
                            f"running on this domain with namespace /{cfg.robot}?")
    if b.goal is not None:
        print(f"hnrn drive: driving to ({b.goal[0]:.2f}, {b.goal[1]:.2f}) with {b.cmd_type} on {b.topics['cmd_vel']}",
              file=sys.stderr, flush=True)
    # What start-up loaded (rclpy, numpy, zenoh) lives to the end: out of the collector's sight,
    # so a step's garbage never triggers a full scan of it in the middle of a round trip.
    gc.collect()
    gc.freeze()
    b.resume("starting")
    b.stepping = True
    next_tick = time.monotonic()
    shown = next_tick
    while True:
        if cfg.step_on == "scan":
            b._step_event.wait(period)
            b._step_event.clear()
        else:
            next_tick += period
            left = next_tick - time.monotonic()
            if left > 0:
                stop.wait(left)
            else:
                next_tick = time.monotonic()
        now = time.monotonic()
        if b.agent_gone.is_set() or agent.poll() is not None:
            b.halt("agent")
            print(f"hnrn drive: the agent process died (exit code {agent.poll()}): robot stopped", file=sys.stderr)
            return "agent_died"
        if stop.is_set():
            b.halt("stop")
            return "interrupted"
        if now - t0 > cfg.timeout_s:
            b.halt("timeout")
            return "timeout"
        if not b.fresh(now):
            if "stale" not in b.halts:
                b.stale_stops += 1
                print("hnrn drive: scan or odometry stale for 0.5 s: robot stopped until both are fresh", file=sys.stderr)
            b.halt("stale")
            continue
        b.resume("stale")
        pose = b.pose_now(now)
        to_go = math.dist(pose[:2], b.goal)
        if to_go < cfg.tolerance_m:
            b.halt("arrived")
            return "arrived"
        if cfg.progress_every_s is not None and now - shown >= cfg.progress_every_s:
            shown = now
            print(f"hnrn drive: {to_go:.2f} m to go, at ({pose[0]:.2f}, {pose[1]:.2f}), {now - t0:.0f} s",
                  file=sys.stderr, flush=True)
        if b.last_cmd_at is not None and now - b.last_cmd_at > cfg.cmd_stale_s:
            b.halt("no-command")  # the agent is late: stand still until it answers again
            b.resume("no-command")
        if cfg.step_on == "timer":
            b.send_state(now)
