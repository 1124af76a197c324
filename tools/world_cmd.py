"""`hnrn world dump`: the debugging view of the world, and how outside checks compare scans.

Runs T steps of a scenario with a simple go-to-goal command (the target controller, eqs 6-8,
or any registered method) and prints, as one JSON object, the arena, the obstacles, the laser
set-up and, for step 0 (the start) through step T, every robot's x, y, yaw, radius, done flags
and scan (metres, beam k at yaw + 2 pi k / n_beams, counter-clockwise). Each step's scan is the
one taken of that step's state, before its command is applied.
"""

from __future__ import annotations

import argparse
import json
import math
import sys


def add_arguments(p) -> None:
    sub = p.add_subparsers(dest="world_command", metavar="ACTION")
    d = sub.add_parser("dump", help="run T steps and print poses, radii and scans", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    d.add_argument("--scenario", default="circle-4", help="scenario name, e.g. random-32, obstacles-8 (default: %(default)s)")
    d.add_argument("--seed", type=int, default=0, help="scenario seed (default: %(default)s)")
    d.add_argument("--steps", type=int, default=10, help="steps to run, T (default: %(default)s)")
    d.add_argument("--method", default="target", help="policy from the registry driving the robots (default: %(default)s)")
    d.add_argument("--backend", choices=["fast", "pybullet", "pybullet-wheeled"], default="fast",
                   help="world backend: the fast world, pybullet with a kinematic or a wheeled base (default: %(default)s)")
    d.add_argument("--json", action="store_true", help="print the dump as one JSON object (otherwise a summary per step)")


def dump(scenario: str, seed: int = 0, steps: int = 10, method: str = "target", backend: str = "fast") -> dict:
    """The dump as a dict (see the module docstring)."""
    from hnrn_core.errors import UserError
    from hnrn_core.policies.base import to_cmd_vel
    from hnrn_core.policies.registry import make_policy
    from hnrn_core.rollout import observe
    from hnrn_core.scenarios import make_scenario
    from hnrn_core.world import World

    if steps < 0:
        raise UserError(f"--steps must be >= 0, got {steps}")
    sc = make_scenario(scenario, seed)
    if backend.startswith("pybullet"):
        from hnrn_core.pybullet_world import PyBulletWorld

        world = PyBulletWorld(sc, base="wheeled" if backend == "pybullet-wheeled" else "kinematic")
    else:
        world = World(sc)
    policy = make_policy(method)
    policy.reset(world.n_robots, seed)
    lid, cfg = world.config.lidar, world.config
    out = {
        "scenario": sc.name, "seed": seed, "method": method, "backend": backend,
        "arena_half_m": sc.arena_half_m, "dt_s": cfg.dt_s,
        "lidar": {"n_beams": lid.n_beams, "range_min_m": lid.range_min_m, "range_max_m": lid.range_max_m,
                  "angle_increment_rad": 2 * math.pi / lid.n_beams},
        "obstacles": sc.obstacles.to_dict(),
        "robots": [{"id": i, "radius": float(sc.radii[i]), "goal": sc.goals[i].tolist()} for i in range(sc.n_robots)],
        "steps": [],
    }
    for t in range(steps + 1):
        obs = observe(world)
        st = world.state
        out["steps"].append({"step": t, "robots": [
            {"id": i, "x": float(st.x[i]), "y": float(st.y[i]), "yaw": float(st.yaw[i]), "radius": float(st.radius[i]),
             "arrived": bool(st.arrived[i]), "collided": bool(st.collided[i]), "scan": obs.scan[i].tolist()}
            for i in range(st.n_robots)]})
        if t == steps:
            break
        cmd = to_cmd_vel(policy.act(obs), cfg)
        cmd[~obs.active] = 0.0
        world.step(cmd)
    if hasattr(world, "close"):
        world.close()
    return out


def run(args) -> int:
    from hnrn_core.errors import UserError

    if args.world_command != "dump":
        raise UserError("name an action: `hnrn world dump --scenario NAME --seed K --steps T --json`")
    d = dump(args.scenario, args.seed, args.steps, args.method, args.backend)
    if args.json:
        json.dump(d, sys.stdout)
        sys.stdout.write("\n")
        return 0
    print(f"{d['scenario']} seed {d['seed']}: {len(d['robots'])} robots, {len(d['obstacles']['circles'])} circles, "
          f"{len(d['obstacles']['boxes'])} boxes, {d['lidar']['n_beams']} beams")
    for s in d["steps"]:
        rs = s["robots"]
        nearest = min(min(r["scan"]) for r in rs)
        print(f"step {s['step']:>4}  arrived {sum(r['arrived'] for r in rs):>3}  collided {sum(r['collided'] for r in rs):>3}"
              f"  nearest laser hit {nearest:.3f} m")
    return 0
