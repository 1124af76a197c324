"""`hnrn drive --ros2 --robot NS --goal X Y`: an HNRN agent drives a ROS 2 robot to a goal.

The robot publishes /NS/scan (sensor_msgs/LaserScan) and /NS/odom (nav_msgs/Odometry) and
listens on /NS/cmd_vel (geometry_msgs/TwistStamped on Jazzy, Twist on Humble: found from the
robot's own subscription). The agent is the fleet's (services/agent.py, the HNRN policy at
10 Hz); the bridge (services/ros2_drive.py) feeds it the robot's scan and odometry and sends its
commands, scaled to the robot's limits. The robot gets zero velocity on arrival, when scan or
odometry go stale for 0.5 s, when the agent dies, on timeout and on Ctrl-C.

Exit codes: 0 arrived, 1 timeout, 2 a usage or set-up error, 3 the agent died, 130 interrupted.
See docs/ros2.md (driving a real TurtleBot3).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict

from hnrn_core.errors import UserError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.description = __doc__
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.add_argument("--ros2", action="store_true", help="drive a ROS 2 robot (required)")
    p.add_argument("--robot", required=True, metavar="NS", help="the robot's ROS namespace: /NS/scan, /NS/odom, /NS/cmd_vel (/ for a robot without one: /scan, ...)")
    p.add_argument("--goal", nargs=2, type=float, default=None, metavar=("X", "Y"),
                   help="goal in the robot's odometry frame, metres (default: wait for /NS/goal_pose, e.g. RViz's 2D Goal Pose)")
    p.add_argument("--v-max", type=float, default=0.22, help="the robot's forward speed limit, m/s (default TurtleBot3 Burger: 0.22)")
    p.add_argument("--w-max", type=float, default=2.84, help="the robot's turn rate limit, rad/s (default Burger: 2.84)")
    p.add_argument("--radius", type=float, default=0.105, help="the robot's radius, m (default Burger: 0.105)")
    p.add_argument("--tolerance", type=float, default=0.3, help="arrived within this distance of the goal, m (default 0.3)")
    p.add_argument("--timeout", type=float, default=120.0, help="give up after this many seconds, robot stopped, exit 1 (default 120)")
    p.add_argument("--cmd-vel-type", choices=("auto", "TwistStamped", "Twist"), default="auto",
                   help="the message type of /NS/cmd_vel (default auto: the type the robot subscribes with)")
    p.add_argument("--step-on", choices=("timer", "scan"), default="timer",
                   help="timer (default): the policy at 10 Hz, each step the latest scan re-projected to the odometry "
                        "pose (LDS-01 sends 5 scans/s); scan: one step per scan (lasers at 10 Hz or more)")
    p.add_argument("--policy", default="hnrn", help="the agent's method (default hnrn)")
    p.add_argument("--startup-timeout", type=float, default=30.0,
                   help="seconds to wait for the robot's topics and the agent (default 30)")
    p.add_argument("--log-dir", default=None, help="where the agent's log goes (default a temporary directory)")
    p.add_argument("--json", action="store_true", help="print one JSON summary line")


def run(args) -> int:
    if not args.ros2:
        raise UserError("hnrn drive drives ROS 2 robots: pass --ros2 (see `hnrn drive --help`)")
    from services.ros2_drive import DriveConfig, drive

    cfg = DriveConfig(robot=args.robot, goal=tuple(args.goal) if args.goal else None, v_max_mps=args.v_max,
                      w_max_rps=args.w_max, radius_m=args.radius, tolerance_m=args.tolerance, timeout_s=args.timeout,
                      cmd_vel_type=args.cmd_vel_type, startup_timeout_s=args.startup_timeout, step_on=args.step_on,
                      policy=args.policy, log_dir=args.log_dir, progress_every_s=None if args.json else 2.0)
    res = drive(cfg)
    if args.json:
        print(json.dumps({**asdict(res), "exit_code": res.exit_code}), flush=True)
    else:
        where = f" at ({res.final_pose[0]:.2f}, {res.final_pose[1]:.2f})" if res.final_pose else ""
        dist = f", {res.distance_m:.2f} m from the goal" if res.distance_m is not None else ""
        print(f"hnrn drive: {res.result}{where}{dist} after {res.elapsed_s:.1f} s, {res.steps} steps, "
              f"{res.commands} commands ({res.cmd_vel_type})", file=sys.stderr)
    return res.exit_code
