"""Policy benchmarks printing JSON: the hazard filter's one-step update against hmmlearn
re-decoding a 30-step window (what the filter replaces), the agent's per-step HNRN inference (warm, in
a loop), and one agent step as a distributed agent runs it every 100 ms (cold caches).

Run: `hnrn bench policy [--repeat N] [--json]` (or `python -m tools.bench_policy [--json]`).
"""

from __future__ import annotations

import json
import subprocess
import sys
import time


def _time(fn, repeat: int) -> float:
    fn()
    t = time.perf_counter()
    for _ in range(repeat):
        fn()
    return (time.perf_counter() - t) / repeat


def bench_hazard(weights_dir=None, window: int = 30, repeat: int = 300) -> dict:
    import numpy as np

    from hnrn_core.policies.hazard import HazardFilter, HazardModel
    from hnrn_core.policies.hnrn import WEIGHTS_DIR
    from hnrn_core.training.hmm_fit import to_gaussian_hmm

    from pathlib import Path

    hm = HazardModel.load(Path(weights_dir or WEIGHTS_DIR) / "hmm.npz")
    ref = to_gaussian_hmm(hm)
    X, _ = ref.sample(window, random_state=0)
    f1 = HazardFilter(hm, 1)
    x1 = X[:1]
    f32 = HazardFilter(hm, 32)
    x32 = np.repeat(X[:1], 32, axis=0)
    out = {
        "window_steps": window,
        "hmmlearn_predict_window_ms": 1e3 * _time(lambda: ref.predict(X), repeat),
        "hmmlearn_predict_proba_window_ms": 1e3 * _time(lambda: ref.predict_proba(X), repeat),
        "filter_update_1_robot_ms": 1e3 * _time(lambda: f1.update(x1), repeat * 3),
        "filter_update_32_robots_ms": 1e3 * _time(lambda: f32.update(x32), repeat),
    }
    out["speedup_vs_predict"] = out["hmmlearn_predict_window_ms"] / out["filter_update_1_robot_ms"]
    return out


def bench_agent_step(weights_dir=None, repeat: int = 500) -> dict:
    import numpy as np

    from hnrn_core.policies.base import Observation
    from hnrn_core.policies.hnrn import make_hnrn

    res = {}
    for n in (1, 32):
        p = make_hnrn(weights_dir)
        p.reset(n, 0)
        rng = np.random.default_rng(0)
        obs = Observation(scan=rng.uniform(0.3, 3.5, (n, 360)), pose=rng.uniform(-5, 5, (n, 3)), velocity=np.zeros((n, 2)),
                          goal=rng.uniform(-5, 5, (n, 2)), radius=np.full(n, 0.225), active=np.ones(n, bool))
        res[f"hnrn_act_{n}_robots_ms"] = 1e3 * _time(lambda: p.act(obs), repeat)
    return res


def bench_agent_step_cold(weights_dir=None, steps: int = 40, gap_s: float = 0.1) -> dict:
    """One agent's step as its Zenoh callback runs it (decode the world's state message, build the
    observation, HNRN act, encode the command), timed in thread CPU with `gap_s` of sleep before
    each step, as an agent woken every 100 ms runs it: caches cold, unlike `hnrn_act_*`'s loop."""
    import threading

    import numpy as np

    from hnrn_core.config import WorldConfig
    from hnrn_core.policies.base import Observation, to_cmd_vel
    from hnrn_core.policies.hnrn import make_hnrn
    from hnrn_core.scenarios import make_scenario
    from hnrn_core.world import World
    from services import messages as msg

    world = World(make_scenario("random-32", 0))
    scans, st, cfg = world.scans(), world.state, WorldConfig()
    payloads = [msg.encode_state(msg.RobotState(
        k * 10**8, k, 0, "robot3", float(st.x[k % 32]), float(st.y[k % 32]), float(st.yaw[k % 32]), 0.3, 0.1,
        float(st.goal[k % 32, 0]), float(st.goal[k % 32, 1]), float(st.radius[k % 32]), 0, cfg.lidar.range_max_m,
        False, 0, 0.3, 0.1, scans[k % 32])) for k in range(steps)]
    policy = make_hnrn(weights_dir)
    policy.reset(1, 0)
    cpu: list[int] = []

    def run() -> None:  # a thread of its own, as Zenoh's callback thread
        for k, data in enumerate(payloads):
            time.sleep(gap_s)
            t0 = time.thread_time_ns()
            s = msg.decode_state(data, "hnrn/w0/robot3/state", robot="robot3", n_beams=scans.shape[1])
            obs = Observation(scan=s.ranges[None, :], pose=np.array([[s.x, s.y, s.yaw]]),
                              velocity=np.array([[s.v_mps, s.w_rps]]), goal=np.array([[s.goal_x, s.goal_y]]),
                              radius=np.array([s.radius_m]), active=np.array([s.active]),
                              range_max_m=s.range_max_m, robot_ids=np.array([3]))
            c = to_cmd_vel(policy.act(obs), cfg)[0]
            msg.encode_cmd_vel(msg.CmdVel(s.stamp_ns, s.step, s.episode, "robot3", float(c[0]), float(c[1])))
            msg.encode_attachment(s.stamp_ns, s.step, s.episode)
            if k >= 5:
                cpu.append(time.thread_time_ns() - t0)

    t = threading.Thread(target=run)
    t.start()
    t.join()
    return {"agent_step_cold_us": float(np.median(cpu)) / 1e3, "agent_step_cold_gap_s": gap_s}


AGENT_START = "import sys, time; t=time.perf_counter(); from hnrn_core.policies.hnrn import make_hnrn; make_hnrn(sys.argv[1] or None); " \
              "hwm = [l.split()[1] for l in open('/proc/self/status') if l.startswith('VmHWM:')][0]; " \
              "print(time.perf_counter()-t, hwm)"
"""VmHWM (this interpreter's own peak, in kB), not ru_maxrss: Linux carries ru_maxrss over exec,
so a child of this bench process (which has hmmlearn and friends loaded) reported the parent's."""


def bench_agent_start(weights_dir=None) -> dict:
    """Import + load of the HNRN policy in a fresh interpreter (what an agent process pays)."""
    out = subprocess.run([sys.executable, "-c", AGENT_START, weights_dir or ""], capture_output=True, text=True, check=True)
    t, rss = out.stdout.split()
    return {"agent_policy_load_s": float(t), "agent_policy_max_rss_mb": int(rss) / 1024}


def add_arguments(p) -> None:
    p.add_argument("--weights-dir", default=None, help="weights directory (default: shipped)")
    p.add_argument("--repeat", type=int, default=None, metavar="N",
                   help="timed calls per figure (default: 300 for hmmlearn and the filter, 500 for HNRN's act, "
                        "40 cold agent steps); a small N gives a quick, noisier look")
    p.add_argument("--json", action="store_true", help="JSON only")


def run(args) -> int:
    from threadpoolctl import threadpool_limits

    from hnrn_core.errors import UserError

    n = args.repeat
    if n is not None and n < 1:
        raise UserError("--repeat must be >= 1")
    hazard, act, cold = ({}, {}, {}) if n is None else ({"repeat": n}, {"repeat": n}, {"steps": n + 5})
    with threadpool_limits(1):
        res = {"bench": "policy", **bench_hazard(args.weights_dir, **hazard), **bench_agent_step(args.weights_dir, **act),
               **bench_agent_step_cold(args.weights_dir, **cold), **bench_agent_start(args.weights_dir)}
    if args.json:
        print(json.dumps(res))
    else:
        for k, v in res.items():
            print(f"{k:<36}{v:.4f}" if isinstance(v, float) else f"{k:<36}{v}")
    return 0


if __name__ == "__main__":  # `python -m tools.bench_policy` is the same as `hnrn bench policy ...`
    from tools.cli import main

    sys.exit(main(["bench", "policy", *sys.argv[1:]]))
