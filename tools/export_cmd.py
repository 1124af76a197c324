"""`hnrn export FORMAT ...`: a recording converted for other tools."""

from __future__ import annotations

import argparse
import json
import sys


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="format", metavar="FORMAT", required=True)
    r = sub.add_parser("rosbag2", help="a rosbag2 folder (MCAP storage, ROS 2 Jazzy types) for ros2 bag info/play",
                       description="Write RUN.mcap (from `hnrn launch --record`) as a rosbag2 folder: /<robot>/scan, "
                                   "/<robot>/odom, /<robot>/goal_pose, /<robot>/cmd_vel, /clock and /tf, stamped with the "
                                   "simulation time. Play it with `ros2 bag play OUT/ --clock` (docs/ros2.md).")
    r.add_argument("recording", metavar="RUN.mcap")
    r.add_argument("out", metavar="OUT/", help="the folder to create (must not exist)")
    r.add_argument("--world", default=None, help="the world to export when the recording has several")
    r.add_argument("--json", action="store_true", help="print the message count per topic as JSON")


def run(args) -> int:
    from tools.export_rosbag2 import export

    counts = export(args.recording, args.out, args.world)
    if args.json:
        print(json.dumps({"out": args.out, "topics": counts}))
    else:
        total = sum(v for k, v in counts.items() if k != "rejected")
        print(f"hnrn export: {total} messages on {len([k for k in counts if k != 'rejected'])} topics -> {args.out}",
              file=sys.stderr)
    return 0
