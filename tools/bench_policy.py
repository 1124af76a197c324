"""Policy benchmarks printing JSON: the hazard filter's one-step update against hmmlearn
re-decoding a 30-step window (SPEC 2.3 / issue 3), and the agent's per-step HNRN inference.

Run: `hnrn bench policy [--json]` (or `python -m tools.bench_policy [--json]`).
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


AGENT_START = "import sys, time; t=time.perf_counter(); from hnrn_core.policies.hnrn import make_hnrn; make_hnrn(sys.argv[1] or None); " \
              "import resource; print(time.perf_counter()-t, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)"


def bench_agent_start(weights_dir=None) -> dict:
    """Import + load of the HNRN policy in a fresh interpreter (what an agent process pays)."""
    out = subprocess.run([sys.executable, "-c", AGENT_START, weights_dir or ""], capture_output=True, text=True, check=True)
    t, rss = out.stdout.split()
    return {"agent_policy_load_s": float(t), "agent_policy_max_rss_mb": int(rss) / 1024}


def add_arguments(p) -> None:
    p.add_argument("--weights-dir", default=None, help="weights directory (default: shipped)")
    p.add_argument("--json", action="store_true", help="JSON only")


def run(args) -> int:
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1):
        res = {"bench": "policy", **bench_hazard(args.weights_dir), **bench_agent_step(args.weights_dir), **bench_agent_start(args.weights_dir)}
    if args.json:
        print(json.dumps(res))
    else:
        for k, v in res.items():
            print(f"{k:<36}{v:.4f}" if isinstance(v, float) else f"{k:<36}{v}")
    return 0


if __name__ == "__main__":  # `python -m tools.bench_policy` is the same as `hnrn bench policy ...`
    from tools.cli import main

    sys.exit(main(["bench", "policy", *sys.argv[1:]]))
