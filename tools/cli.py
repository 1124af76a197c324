"""`hnrn`: the one command line of the project. Each subcommand lives in its own module,
imported only when used, so `hnrn --help` is instant and a broken part cannot break the rest.

A module named here provides `add_arguments(parser)` and `run(args) -> int | None`.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from hnrn_core.errors import UserError

# (command, module, one-line help)
COMMANDS: list[tuple[str, str, str]] = [
    ("scenarios", "tools.scenarios_cmd", "list the scenario families"),
    ("world", "tools.world_cmd", "inspect the world: `hnrn world dump` prints steps as JSON"),
    ("render", "tools.render", "draw a scenario's arena, robots, targets and trajectories to PNG"),
    ("evaluate", "tools.evaluate", "run episodes of a method and print the navigation metrics (or the whole Table 2)"),
    ("train", "tools.train", "train a model: hmm, ddpg, supervised, e2e-rl, two-stage"),
    ("bench", "tools.bench", "benchmarks printing JSON: world, distributed, soak, policy, codec, ros2"),
    ("plots", "tools.plots", "figures from training logs: fig4 (actor loss, success with 20 robots, per regime)"),
    ("launch", "deploy.launch_cli", "spawn world, agents, recorder (and learner) over Zenoh on this machine"),
    ("replay", "tools.replay", "re-publish, render or verify an MCAP recording"),
    ("demo", "tools.demo", "the main job: a local multi-process run on loopback, recorded"),
    ("serve", "services.main", "run one service (world, agent, learner, recorder) in this process"),
    ("drive", "tools.drive", "an HNRN agent drives a ROS 2 robot to a goal: hnrn drive --ros2 --robot NS --goal X Y"),
    ("export", "tools.export_cmd", "convert a recording: hnrn export rosbag2 RUN.mcap OUT/ (for ROS 2 tools)"),
]


def build_parser() -> tuple[argparse.ArgumentParser, dict]:
    parser = argparse.ArgumentParser(prog="hnrn", description="HNRN: hierarchical RL for decentralized multi-robot navigation.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    modules = {}
    wanted = sys.argv[1] if len(sys.argv) > 1 else None
    for name, module, help_text in COMMANDS:
        p = sub.add_parser(name, help=help_text, description=help_text)
        # Import only the module of the command being run; the others just list their help line.
        if name == wanted:
            try:
                mod = importlib.import_module(module)
            except ModuleNotFoundError as exc:
                if exc.name and exc.name.startswith(module.split(".")[0]):
                    raise UserError(f"`hnrn {name}` is not available in this build ({exc.name} missing)") from exc
                raise
            mod.add_arguments(p)
            modules[name] = mod
    return parser, modules


def main(argv: list[str] | None = None) -> int:
    if argv is not None:
        sys.argv = ["hnrn", *argv]
    try:
        parser, modules = build_parser()
        args = parser.parse_args()
        if args.command is None:
            parser.print_help()
            return 0
        rc = modules[args.command].run(args)
        return int(rc or 0)
    except UserError as exc:
        print(f"hnrn: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("hnrn: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
