"""`hnrn serve ROLE ...` (also `python -m services.main ROLE ...`): run one service here.

Argument parsing lives only here; each service gets one config dataclass and one
`main(config)`. The launcher starts children with `python -m services.main` so an agent imports
nothing but its own service (no torch, no numba). The Zenoh layer is layered: an optional json5
file (`--zenoh-config`), then `--mode/--connect/--listen`.
"""

from __future__ import annotations

import argparse
import faulthandler
import json
import signal
import sys

from hnrn_core.errors import UserError

ROLES = ("router", "world", "agent", "learner", "recorder", "foxglove", "ros2-bridge")


def _zenoh_args(p: argparse.ArgumentParser, mode: str, listen: bool = False) -> None:
    g = p.add_argument_group("zenoh")
    g.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                   help="endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable; default the local router)")
    if listen:
        g.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                       help="endpoint to listen on (default tcp/127.0.0.1:7447)")
    g.add_argument("--zenoh-mode", default=mode, choices=("client", "peer", "router"), help=f"session mode (default {mode})")
    g.add_argument("--zenoh-config", default=None, metavar="FILE", help="a zenoh json5 config used as the base")


def _zenoh_from(args, listen_default=None):
    from services.transport import DEFAULT_PORT, ZenohConfig

    if args.connect is not None:
        connect = args.connect
    elif args.zenoh_mode == "router" or args.zenoh_config:
        connect = []  # a router connects to nobody by default; a config file names its own endpoints
    else:
        connect = [f"tcp/127.0.0.1:{DEFAULT_PORT}"]
    listen = getattr(args, "listen", None) or ([] if args.zenoh_config else (listen_default or []))
    return ZenohConfig(mode=args.zenoh_mode, connect=connect, listen=listen, config_file=args.zenoh_config)


def _positive(kind):
    def parse(text):
        value = kind(text)
        if value < 0:
            raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
        return value
    return parse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="role", metavar="ROLE", required=True)

    p = sub.add_parser("router", help="the Zenoh router every other service connects to")
    _zenoh_args(p, "router", listen=True)

    p = sub.add_parser("world", help="owns the simulation: publishes scans/poses, applies cmd_vel")
    p.add_argument("--world", default="w0", help="the <world> key segment")
    p.add_argument("--scenario", default="circle-4", help="scenario name, e.g. circle-16 (see `hnrn scenarios`), or a comma-separated "
                   "cycle, e.g. random-32,random-20 (one per episode in turn; smaller layouts' spare robots sit out)")
    p.add_argument("--seed", type=_positive(int), default=0)
    p.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    p.add_argument("--episodes", type=_positive(int), default=1, help="episodes to run (0 = until stopped)")
    p.add_argument("--max-steps", type=_positive(int), default=None, help="step cap per episode (default 600 = 60 s)")
    p.add_argument("--backend", choices=("fast", "pybullet"), default="fast")
    p.add_argument("--wait-for", action="append", default=[], metavar="WHO",
                   help="also wait for this liveliness token before step 0 (e.g. recorder)")
    p.add_argument("--lockstep-timeout", type=float, default=2.0, help="lockstep: seconds to wait for commands")
    p.add_argument("--startup-timeout", type=float, default=60.0, help="seconds to wait for all agents")
    p.add_argument("--result", default=None, metavar="FILE", help="write metrics and timings as JSON here")
    p.add_argument("--start-without-missing", action="store_true",
                   help="at --startup-timeout, start with the agents that are live (their robots lost until they come)")
    p.add_argument("--no-early-stop", action="store_true", help="run every episode to its cap even when all robots are done")
    p.add_argument("--pace-by-learner", action="store_true",
                   help="lockstep training: run at most --max-lead-steps ahead of the steps the learner took "
                        "(hnrn/<world>/learner/consumed); needs --wait-for learner")
    p.add_argument("--max-lead-steps", type=int, default=None, metavar="N",
                   help="with --pace-by-learner: steps the world may run ahead of the learner (default 8, at least 4)")
    _zenoh_args(p, "client")

    p = sub.add_parser("agent", help="one robot's controller (the HNRN policy by default)")
    p.add_argument("--world", default="w0")
    p.add_argument("--robot", required=True, help="robot id, e.g. robot3")
    p.add_argument("--policy", default="hnrn", help="method name (hnrn, target, ...)")
    p.add_argument("--policy-options", default="{}", help="JSON dict of policy options, e.g. '{\"exploration_noise\": 0.1}'")
    p.add_argument("--learn", action="store_true", help="publish experience for the learner")
    p.add_argument("--experience-batch", type=int, default=10)
    p.add_argument("--reward", default=None, metavar="JSON",
                   help="the training run's reward spec (hnrn_core.training.transitions.RewardSpec as a JSON object; "
                        "default: the paper's collision-only reward)")
    p.add_argument("--noise-schedule", default=None, metavar="START,FINAL,UPDATES",
                   help="exploration noise after each weights swap: linear from START to FINAL over UPDATES updates")
    p.add_argument("--no-inline", action="store_true", help="act in the main thread instead of the Zenoh callback")
    _zenoh_args(p, "client")

    p = sub.add_parser("learner", help="DDPG on the experience of every agent of every world")
    p.add_argument("--worlds", default="*", help="comma-separated worlds to learn from (default all: hnrn/*/*/experience)")
    p.add_argument("--checkpoint-dir", default=None, help="resume from / save checkpoints here")
    p.add_argument("--publish-every", type=float, default=1.0, help="seconds between weight publications")
    p.add_argument("--updates-per-batch", type=float, default=1.0, help="DDPG updates per received transition")
    p.add_argument("--seed", type=_positive(int), default=0)
    p.add_argument("--init-actor", default=None, metavar="NPZ", help="start from these actor weights")
    p.add_argument("--max-updates", type=_positive(int), default=0, help="stop after this many updates (0 = never)")
    p.add_argument("--log", default=None, metavar="CSV", help="training log")
    p.add_argument("--learning-starts", type=_positive(int), default=2000, help="transitions before the first update")
    p.add_argument("--variant", choices=("memory", "hnrn"), default=None,
                   help="the actor trained (hnrn train ddpg --variant): memory = the shipped hnrn actor, hnrn = the "
                        "paper's scan-only actor; sets the experience's input size (default: --init-actor's, else memory)")
    p.add_argument("--result", default=None, metavar="FILE", help="write the final statistics as JSON here")
    _zenoh_args(p, "client")

    p = sub.add_parser("recorder", help="write every hnrn/** message to MCAP")
    p.add_argument("--output", required=True, metavar="FILE.mcap")
    p.add_argument("--key", default="hnrn/**")
    p.add_argument("--world", default="w0", help="its liveliness token lives under this world")
    p.add_argument("--flush-every", type=float, default=0.5, help="seconds between forced chunk flushes")
    p.add_argument("--since-ns", type=_positive(int), default=None, metavar="NS",
                   help="fetch from the publishers' caches everything since this wall time (ns since the epoch; "
                        "a restarted recorder: its predecessor's death)")
    _zenoh_args(p, "client")

    p = sub.add_parser("foxglove", help="serve every hnrn/** message live to Foxglove (WebSocket)")
    p.add_argument("--host", default="127.0.0.1", help="bind address (default loopback only)")
    p.add_argument("--port", type=int, default=8765)
    _zenoh_args(p, "client")

    p = sub.add_parser("ros2-bridge", help="publish one world's fleet on ROS 2 topics (needs the ros2 extra)",
                       description="Publish one world's fleet on ROS 2: /<robot>/scan, /<robot>/odom, "
                                   "/<robot>/goal_pose, /<robot>/cmd_vel, /clock and /tf (docs/ros2.md).")
    p.add_argument("--world", default="w0")
    p.add_argument("--result", default=None, metavar="FILE", help="write the counts and CPU used as JSON here at exit")
    _zenoh_args(p, "client")


def run(args) -> int:
    from services.transport import apply_launcher_environment

    apply_launcher_environment()
    role = args.role
    if role == "router":
        from services.router import RouterConfig, main

        return main(RouterConfig(zenoh=_zenoh_from(args, ["tcp/127.0.0.1:7447"])))
    if role == "world":
        from services.world import WorldServiceConfig, main

        if args.max_lead_steps is not None and not args.pace_by_learner:
            raise UserError("--max-lead-steps goes with --pace-by-learner")

        return main(WorldServiceConfig(
            world=args.world, scenario=args.scenario, seed=args.seed, mode=args.mode, episodes=args.episodes,
            max_steps=args.max_steps, backend=args.backend, wait_for=args.wait_for,
            lockstep_timeout_s=args.lockstep_timeout, startup_timeout_s=args.startup_timeout,
            result_file=args.result, stop_when_done=not args.no_early_stop,
            start_without_missing=args.start_without_missing, pace_by_learner=args.pace_by_learner,
            **({"max_lead_steps": args.max_lead_steps} if args.max_lead_steps is not None else {}),
            zenoh=_zenoh_from(args)))
    if role == "agent":
        from services.agent import AgentConfig, main

        try:
            options = json.loads(args.policy_options)
        except json.JSONDecodeError as exc:
            raise UserError(f"--policy-options is not JSON ({exc}): pass e.g. '{{\"exploration_noise\": 0.1}}'") from None
        try:
            reward = None if args.reward is None else json.loads(args.reward)
            schedule = None if args.noise_schedule is None else [float(x) for x in args.noise_schedule.split(",")]
        except (json.JSONDecodeError, ValueError) as exc:
            raise UserError(f"--reward must be a JSON object and --noise-schedule START,FINAL,UPDATES ({exc})") from None
        if reward is not None and not isinstance(reward, dict):
            raise UserError(f"--reward must be a JSON object, got {args.reward!r}")
        return main(AgentConfig(world=args.world, robot=args.robot, policy=args.policy, policy_options=options,
                                learn=args.learn, experience_batch=args.experience_batch, inline=not args.no_inline,
                                reward=reward, noise_schedule=schedule, zenoh=_zenoh_from(args)))
    if role == "learner":
        from services.learner import LearnerConfig, main

        return main(LearnerConfig(
            worlds=args.worlds, checkpoint_dir=args.checkpoint_dir, publish_every_s=args.publish_every,
            updates_per_transition=args.updates_per_batch, seed=args.seed, init_actor=args.init_actor,
            max_updates=args.max_updates, log_csv=args.log, learning_starts=args.learning_starts,
            result_file=args.result, variant=args.variant, zenoh=_zenoh_from(args)))
    if role == "recorder":
        from services.recorder import RecorderConfig, main

        return main(RecorderConfig(output=args.output, key=args.key, world=args.world,
                                   flush_every_s=args.flush_every, since_ns=args.since_ns, zenoh=_zenoh_from(args)))
    if role == "foxglove":
        from services.foxglove_bridge import FoxgloveConfig, main

        return main(FoxgloveConfig(host=args.host, port=args.port, zenoh=_zenoh_from(args)))
    if role == "ros2-bridge":
        from services.ros2_bridge import Ros2BridgeConfig, main

        return main(Ros2BridgeConfig(world=args.world, result_file=args.result, zenoh=_zenoh_from(args)))
    raise UserError(f"unknown role {role!r}: use one of {', '.join(ROLES)}")


def cli(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m services.main", description=__doc__.splitlines()[0])
    add_arguments(parser)
    args = parser.parse_args(argv)
    # A service that does not stop on SIGTERM gets SIGUSR1 from its launcher before the SIGKILL:
    # its log then shows where every thread was stuck.
    faulthandler.register(signal.SIGUSR1, all_threads=True)
    try:
        return int(run(args) or 0)
    except UserError as exc:
        print(f"hnrn serve {args.role}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(cli())
