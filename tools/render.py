"""`hnrn render`: a picture of an episode: arena, obstacles, robots, targets and trajectories.

Runs one episode of a method (default: the target controller), or only lays the scenario out,
and draws it with `tools.drawing` (the drawing `hnrn replay --render` uses too).
"""

from __future__ import annotations

from tools.drawing import draw_episode


def add_arguments(p) -> None:
    p.add_argument("--scenario", default="circle-8", help="scenario name, e.g. random-20, obstacles-8 (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="scenario and policy seed (default: %(default)s)")
    p.add_argument("--out", default="run.png", help="PNG to write (default: %(default)s)")
    p.add_argument("--method", default="target", help="method from the registry driving the robots (default: %(default)s)")
    p.add_argument("--max-steps", type=int, default=None, help="step cap (default: 60 s = 600 steps)")
    p.add_argument("--layout-only", action="store_true", help="draw starts and targets without running an episode")
    p.add_argument("--show-scan", type=int, default=None, metavar="ROBOT",
                   help="also draw this robot's laser scan at its last pose")


def run(args) -> int:
    from hnrn_core.errors import UserError
    from hnrn_core.policies.registry import make_policy
    from hnrn_core.rollout import run_episode
    from hnrn_core.scenarios import make_scenario
    from hnrn_core.world import World

    if not str(args.out).lower().endswith(".png"):
        raise UserError(f"--out must name a .png file, got {args.out!r}")
    sc = make_scenario(args.scenario, args.seed)
    if args.show_scan is not None and not 0 <= args.show_scan < sc.n_robots:
        raise UserError(f"--show-scan must be a robot index 0..{sc.n_robots - 1}, got {args.show_scan}")
    title = f"{sc.name}  seed {args.seed}"
    if args.layout_only:
        scan = None
        if args.show_scan is not None:
            scan = (args.show_scan, World(sc).scans()[args.show_scan])
        out = draw_episode(sc, None, args.out, title=title, subtitle="layout: starts, targets, straight lines", scan=scan)
    else:
        policy = make_policy(args.method)
        res = run_episode(World(sc), policy, seed=args.seed, max_steps=args.max_steps, record=True)
        poses, _ = res.trajectory.arrays()
        m, st = res.metrics, res.world.state
        when = f"all arrived in {m.time_spent_s:.1f} s" if m.success else f"{int(st.arrived.sum())}/{sc.n_robots} arrived"
        path = f", mean path {m.path_length_m:.2f} m" if st.arrived.any() else ""
        subtitle = f"method {args.method}: {when}, collisions {int(st.collided.sum())}, {m.steps} steps{path}"
        scan = None if args.show_scan is None else (args.show_scan, res.world.scans()[args.show_scan])
        out = draw_episode(sc, poses, args.out, title=title, subtitle=subtitle, arrived=st.arrived, collided=st.collided,
                           goal_tolerance_m=res.world.config.goal_tolerance_m, scan=scan,
                           range_max_m=res.world.config.lidar.range_max_m)
    print(out)
    return 0
