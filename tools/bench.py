"""`hnrn bench <name>`: benchmarks printing JSON. Each bench lives in its own module providing
`add_arguments(parser)` and `run(args)`; only the one being run is imported, so a bench whose
part of the project is missing fails with one clear line and does not break the others.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from hnrn_core.errors import UserError

# (name, module, one-line help)
BENCHES: list[tuple[str, str, str]] = [
    ("world", "tools.bench_world", "steps/s of random-32 (laser + kinematics + collisions), fast world vs pybullet"),
    ("distributed", "tools.bench_distributed", "the distributed system over Zenoh: step rate and latencies"),
    ("soak", "tools.bench_soak", "a long distributed run with faults: losses, restarts, memory"),
    ("policy", "tools.bench_policy", "policy side: hazard filter update vs hmmlearn, agent step and start-up"),
    ("hazard", "tools.bench_policy", "alias of `policy`"),
    ("codec", "tools.bench_codec", "per-step messages coded by services/wire.py vs protobuf alone, us per message"),
    ("learner-netns", "deploy.netns_learner",
     "the learner in its own network namespace (as on another host) vs beside the fleet: experience/s, updates/s, swaps"),
    ("ros2", "tools.bench_ros2", "ROS 2 bridges: scan -> cmd_vel round trip vs pure rclpy, fleet bridge CPU per robot"),
]


def _load(name: str, module: str):
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as exc:
        if exc.name and (exc.name == module or module.startswith(exc.name + ".")):
            raise UserError(f"`hnrn bench {name}` is not available in this build ({module} is missing)") from None
        raise


def add_arguments(p) -> None:
    sub = p.add_subparsers(dest="bench", metavar="BENCH")
    argv = sys.argv[1:]
    wanted = argv[1] if len(argv) > 1 and argv[0] == "bench" else None
    p.set_defaults(_bench_modules={})
    for name, module, help_text in BENCHES:
        sp = sub.add_parser(name, help=help_text, description=help_text)
        if name == wanted:
            mod = _load(name, module)
            if mod.__doc__:
                sp.description = mod.__doc__
                sp.formatter_class = argparse.RawDescriptionHelpFormatter
            mod.add_arguments(sp)
            p.set_defaults(_bench_modules={name: mod})


def run(args) -> int:
    if args.bench is None:
        names = ", ".join(n for n, _, _ in BENCHES)
        raise UserError(f"name a benchmark: `hnrn bench {{{names}}} --help`")
    mod = args._bench_modules.get(args.bench)
    if mod is None:  # parsed without going through the command line (e.g. tests)
        module = dict((n, m) for n, m, _ in BENCHES)[args.bench]
        mod = _load(args.bench, module)
    return int(mod.run(args) or 0)
