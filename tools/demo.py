"""`hnrn demo` (`make demo`): the main job in one command.

A 16-robot circle over Zenoh on loopback: router, world, 16 agent processes (HNRN), recorder;
then the trajectories drawn from the recording, and `replay --verify` on it. Prints where the
MCAP file (open it in Foxglove with deploy/foxglove/hnrn-layout.json) and the PNG are.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from deploy.launch import LaunchConfig, launch, summary_lines


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", default="circle-16")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    parser.add_argument("--out-dir", default="runs/demo", help="where the MCAP and PNG go")
    parser.add_argument("--policy", default="hnrn")
    parser.add_argument("--foxglove", action="store_true", help="also serve the live run to Foxglove (ws://127.0.0.1:PORT)")
    parser.add_argument("--foxglove-port", type=int, default=LaunchConfig.foxglove_port, metavar="PORT",
                        help="with --foxglove: the WebSocket port (default: %(default)s)")


def run(args) -> int:
    from tools.replay import label, load, render, verify_episode

    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    mcap = out / f"{args.scenario}-seed{args.seed}.mcap"
    png = out / f"{args.scenario}-seed{args.seed}.png"
    res = launch(LaunchConfig(scenario=args.scenario, seed=args.seed, mode=args.mode, record=str(mcap),
                              policy=args.policy, foxglove=args.foxglove, foxglove_port=args.foxglove_port,
                              log_dir=str(out / "logs")))
    for line in summary_lines(res):
        print(line)
    if res.returncode != 0:
        return res.returncode
    rec = load(str(mcap))
    render(rec, str(png))
    diverged = []
    for key in sorted(rec.episodes):
        v = verify_episode(rec.episodes[key])
        ep = label(key)
        if not v["verified"]:
            diverged.append(ep)
        if "max_divergence" in v:
            print(f"replay --verify {ep}: max divergence {v['max_divergence']:.3g} over {v['steps']} steps "
                  f"({'reproducible' if v['verified'] else 'DIVERGES'})")
        else:
            print(f"replay --verify {ep}: not verified ({v.get('reason')})")
    print(f"MCAP recording: {mcap.resolve()}  (Foxglove: open it with deploy/foxglove/hnrn-layout.json)")
    print(f"trajectory PNG: {png.resolve()}")
    failed = [f"{w['world']} episode {e['episode']}" for w in res.worlds for e in w["episodes"] if not e["metrics"]["success"]]
    if not rec.episodes:
        diverged.append("(none recorded)")
    if diverged or failed:
        what = ([f"the replay of {', '.join(map(str, diverged))} diverges"] if diverged else []) + \
               ([f"{', '.join(failed)} failed (not every robot arrived)"] if failed else [])
        print(f"hnrn demo: {'; '.join(what)}: see the summary above and {out / 'logs'}", file=sys.stderr)
        return 1
    return 0
