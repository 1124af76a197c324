"""`hnrn launch`'s command line: its options, and the run they make (`deploy.launch.launch`)."""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict

from deploy.launch import LaunchConfig, RestartPolicy, launch, summary_lines
from hnrn_core.errors import UserError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", default="circle-4", help="scenario, e.g. circle-16 (or a family with --agents)")
    parser.add_argument("--agents", type=int, default=None, help="robots = agent processes per world")
    parser.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep",
                        help="lockstep: step when every command is in (deterministic); realtime: 10 Hz with a 0.3 s watchdog")
    parser.add_argument("--learn", action="store_true", help="agents publish experience, a learner trains and publishes weights")
    parser.add_argument("--record", default=None, metavar="FILE.mcap", help="record every message to this MCAP file")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--backend", choices=("fast", "pybullet"), default="fast")
    parser.add_argument("--episodes", type=int, default=1, help="episodes per world (0 = until --duration)")
    parser.add_argument("--max-steps", type=int, default=None, help="step cap per episode (default 600 = 60 s)")
    parser.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    parser.add_argument("--policy", default="hnrn", help="agent method (default hnrn)")
    parser.add_argument("--worlds", type=int, default=1, help="world services feeding one learner (scale-out)")
    parser.add_argument("--foxglove", action="store_true", help="also serve the live run to Foxglove on ws://127.0.0.1:PORT")
    parser.add_argument("--foxglove-port", type=int, default=LaunchConfig.foxglove_port, metavar="PORT",
                        help="with --foxglove: the WebSocket port (default: %(default)s)")
    parser.add_argument("--ros2", action="store_true",
                        help="also publish the fleet on ROS 2 (/robotN/scan, /robotN/odom, /robotN/goal_pose, "
                             "/robotN/cmd_vel, /clock, /tf; needs the ros2 extra, see docs/ros2.md)")
    parser.add_argument("--log-dir", default=None, help="children's logs (default a temporary directory)")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument("--no-progress", action="store_true")
    parser.add_argument("--respawn", action="store_true",
                        help="restart dead agents, learner, recorder and Foxglove bridge (back-off 0.5 s doubling to 8 s, "
                             "at most 5 restarts a minute each); without it the run goes on without them")
    parser.add_argument("--restart-budget", type=int, default=5, metavar="N",
                        help="--respawn: restarts of one process allowed within --restart-window before it is given up")
    parser.add_argument("--restart-window", type=float, default=60.0, metavar="S")
    parser.add_argument("--startup-timeout", type=float, default=60.0, metavar="S",
                        help="seconds the world waits for every agent; then it starts with those that are live "
                             "(the others' robots lost until their agents come)")
    g = parser.add_argument_group("services on other hosts (docs/design.md, deploy/README.md)")
    g.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                   help="the router also listens here, for services on other hosts (e.g. tcp/0.0.0.0:7447; repeatable)")
    g.add_argument("--port", type=int, default=None, help="the router's loopback port (default a free one)")
    g.add_argument("--no-local-learner", action="store_true",
                   help="with --learn: start no learner here; the worlds wait for one to connect (`hnrn serve learner "
                        "--connect tcp/THIS_HOST:7447 --worlds w0` on another host)")
    parser.add_argument("--no-pin-agents", action="store_true",
                        help="let Linux place the agent processes (default: agent i pinned to CPU i mod n, so agents "
                             "woken together spread over every core even when another process holds one)")


def config_from_args(args) -> LaunchConfig:
    if args.episodes < 0:
        raise UserError(f"--episodes must be >= 0, got {args.episodes}")
    if args.episodes == 0 and args.duration is None:
        raise UserError("--episodes 0 runs forever: pass --duration SECONDS")
    if args.restart_budget < 0 or not args.restart_window > 0 or not args.startup_timeout > 0:
        raise UserError("--restart-budget must be >= 0, --restart-window and --startup-timeout positive")
    if args.no_local_learner and not args.learn:
        raise UserError("--no-local-learner goes with --learn (it says where the learner runs)")
    if args.port is not None and not 0 < args.port < 65536:
        raise UserError(f"--port must be in 1..65535, got {args.port}")
    clash = [e for e in args.listen if args.port is not None and e.endswith(f":{args.port}")]
    if clash:
        raise UserError(f"--listen {clash[0]} uses the loopback --port {args.port}: give it another port")
    return LaunchConfig(scenario=args.scenario, agents=args.agents, mode=args.mode, learn=args.learn, record=args.record,
                        seed=args.seed, backend=args.backend, episodes=args.episodes, max_steps=args.max_steps,
                        policy=args.policy, worlds=args.worlds, foxglove=args.foxglove, foxglove_port=args.foxglove_port, log_dir=args.log_dir,
                        progress=not args.no_progress, duration_s=args.duration, pin_agents=not args.no_pin_agents,
                        respawn=args.respawn, ros2=args.ros2, startup_timeout_s=args.startup_timeout,
                        restart_policy=RestartPolicy(budget=args.restart_budget, window_s=args.restart_window),
                        listen=list(args.listen), port=args.port, external_learner=args.no_local_learner)


def run(args) -> int:
    res = launch(config_from_args(args))
    if args.json:
        print(json.dumps(asdict(res), default=str))
    else:
        for line in summary_lines(res):
            print(line)
    return res.returncode
