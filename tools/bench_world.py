"""`hnrn bench world`: how fast one world step is (laser + kinematics + collisions), fast backend
against pybullet, measured in the same run on one core with the same seeded commands.

A step is `world.step(cmd)` followed by `world.scans()` for every robot, which is what the
trainers, the evaluation and the world service do each control period. The commands are a
seeded random sequence (forward 0-1 m/s, turn -1..1 rad/s); when every robot is done the world
is reset (inside the timing). The first calls (numba compilation or cache load, pybullet
set-up) are warm-up and are not timed; each backend is timed `--repeats` times and the best
repeat is reported (with the median next to it), as timeit does, since other processes on a
shared machine only ever slow a repeat down. `steps_per_cpu_s` divides by the CPU time the
process got instead of wall time: on a crowded machine (see `load_average_1min`) it is the rate
one dedicated core would give.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time

import numpy as np


def add_arguments(p) -> None:
    p.add_argument("--agents", type=int, default=32, help="robots (default: %(default)s)")
    p.add_argument("--beams", type=int, default=360, help="laser beams per robot (default: %(default)s)")
    p.add_argument("--scenario", default=None, help="scenario name (default: random-<agents>)")
    p.add_argument("--seed", type=int, default=0, help="scenario and command seed (default: %(default)s)")
    p.add_argument("--steps", type=int, default=2000, help="timed steps of the fast world per repeat (default: %(default)s)")
    p.add_argument("--pybullet-steps", type=int, default=40, help="timed steps of pybullet per repeat (default: %(default)s)")
    p.add_argument("--repeats", type=int, default=3, help="timed repeats per backend; the best is reported (default: %(default)s)")
    p.add_argument("--no-pybullet", action="store_true", help="time the fast world only")
    p.add_argument("--no-pin", action="store_true", help="do not pin the process to one CPU core")
    p.add_argument("--json", action="store_true", help="print one JSON line")


def pin_to_one_core() -> int | None:
    """Run on one core, so the figure is a per-core rate whatever else the machine runs."""
    if not hasattr(os, "sched_setaffinity"):
        return None
    cores = sorted(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cores[-1]})
    return cores[-1]


def commands(n_steps: int, n_robots: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng([seed, 7])
    return np.stack([rng.uniform(0.0, 1.0, (n_steps, n_robots)), rng.uniform(-1.0, 1.0, (n_steps, n_robots))], axis=-1)


def time_backend(world, cmds: np.ndarray, warmup: int, repeats: int) -> dict:
    """Seconds per step (best and median over repeats), and the split into step vs scans."""
    for k in range(warmup):
        world.step(cmds[k % len(cmds)])
        world.scans()
    world.reset()
    totals, cpu, step_s, scan_s = [], [], [], []
    for _ in range(repeats):
        world.reset()
        t_step = t_scan = 0.0
        c0 = time.process_time()
        t0 = time.perf_counter()
        for cmd in cmds:
            a = time.perf_counter()
            world.step(cmd)
            b = time.perf_counter()
            world.scans()
            c = time.perf_counter()
            t_step += b - a
            t_scan += c - b
            if world.all_done:
                world.reset()
        totals.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        step_s.append(t_step)
        scan_s.append(t_scan)
    best = int(np.argmin(totals))
    n = len(cmds)
    return {"best_s": totals[best] / n, "median_s": float(np.median(totals)) / n, "cpu_s": min(cpu) / n,
            "step_ms": 1e3 * step_s[best] / n, "scans_ms": 1e3 * scan_s[best] / n}


def scan_agreement(scenario, config, cmds: np.ndarray, tol_m: float = 1e-3) -> dict:
    """Both backends stepped with the same commands: fraction of beams agreeing within tol_m."""
    from hnrn_core.pybullet_world import PyBulletWorld
    from hnrn_core.world import World

    fast = World(scenario, config)
    slow = PyBulletWorld(scenario, config)
    try:
        errs = []
        for cmd in cmds:
            fast.step(cmd)
            slow.step(cmd)
            if not np.array_equal(fast.state.pose(), slow.state.pose()):
                raise RuntimeError("the kinematic backends diverged: file a bug")
            errs.append(np.abs(fast.scans() - slow.scans()).ravel())
    finally:
        slow.close()
    err = np.concatenate(errs)
    return {"scan_agreement_1mm": float(np.mean(err <= tol_m)), "scan_abs_diff_p999_m": float(np.quantile(err, 0.999)),
            "scan_beams_compared": int(err.size)}


def bench_world(agents: int = 32, beams: int = 360, scenario: str | None = None, seed: int = 0, steps: int = 2000,
                pybullet_steps: int = 40, repeats: int = 3, with_pybullet: bool = True, progress: bool = False) -> dict:
    from threadpoolctl import threadpool_limits

    from hnrn_core.config import LidarConfig, WorldConfig
    from hnrn_core.errors import UserError
    from hnrn_core.scenarios import make_scenario
    from hnrn_core.world import World

    if agents < 1 or beams < 1 or steps < 1 or pybullet_steps < 1 or repeats < 1:
        raise UserError("--agents, --beams, --steps, --pybullet-steps and --repeats must be positive")
    name = scenario or f"random-{agents}"
    sc = make_scenario(name, seed)
    config = WorldConfig(lidar=LidarConfig(n_beams=beams))
    cmds = commands(steps, sc.n_robots, seed)
    out = {"bench": "world", "scenario": name, "seed": seed, "agents": sc.n_robots, "beams": beams}
    with threadpool_limits(1):
        if progress:
            print(f"fast world: {steps} steps x {repeats}", file=sys.stderr)
        fast = time_backend(World(sc, config), cmds, warmup=50, repeats=repeats)
        out.update(steps=steps, steps_per_s=1.0 / fast["best_s"], steps_per_s_median=1.0 / fast["median_s"],
                   steps_per_cpu_s=1.0 / fast["cpu_s"], step_ms=fast["step_ms"], scans_ms=fast["scans_ms"])
        if with_pybullet:
            from hnrn_core.pybullet_world import PyBulletWorld

            if progress:
                print(f"pybullet: {pybullet_steps} steps x {repeats}", file=sys.stderr)
            world = PyBulletWorld(sc, config)
            try:
                slow = time_backend(world, cmds[:pybullet_steps], warmup=3, repeats=repeats)
            finally:
                world.close()
            out.update(scan_agreement(sc, config, cmds[:pybullet_steps]))
            out.update(pybullet_steps=pybullet_steps, pybullet_steps_per_s=1.0 / slow["best_s"],
                       pybullet_steps_per_s_median=1.0 / slow["median_s"], pybullet_steps_per_cpu_s=1.0 / slow["cpu_s"],
                       pybullet_step_ms=slow["step_ms"], pybullet_scans_ms=slow["scans_ms"],
                       speedup_vs_pybullet=slow["best_s"] / fast["best_s"],
                       speedup_vs_pybullet_cpu=slow["cpu_s"] / fast["cpu_s"])
    return out


def run(args) -> int:
    core = None if args.no_pin else pin_to_one_core()
    res = bench_world(args.agents, args.beams, args.scenario, args.seed, args.steps, args.pybullet_steps,
                      args.repeats, with_pybullet=not args.no_pybullet, progress=not args.json)
    res.update(cpu_core=core, load_average_1min=os.getloadavg()[0], python=platform.python_version())
    if args.json:
        print(json.dumps(res))
        return 0
    for k, v in res.items():
        print(f"{k:<28}{v:.4g}" if isinstance(v, float) else f"{k:<28}{v}")
    return 0
