"""Sweep orca-tuned parameters on tuning seeds (1000+, never the evaluation seeds 0..E-1).

    python -m tools.tune_orca --episodes 20 --seed 1000 > tune.jsonl

One JSON line per (parameter, value): success/collision/timeout on circle-16, random-20,
random-32; `hnrn_core.policies.orca.TUNED` holds the values chosen from such a sweep.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp

from hnrn_core.metrics import aggregate
from hnrn_core.policies.orca import make_orca_tuned
from hnrn_core.rollout import run_scenario

GRID = {
    "pref_bias_rad": [0.0, -0.1, -0.15, -0.3],
    "detour_steps": [8, 30],
    "detour_rad": [1.0, 2.0],
    "time_horizon_s": [1.0, 3.0],
    "time_horizon_obst_s": [0.5, 2.0],
    "radius_margin_m": [0.02, 0.1],
    "heading_gain": [2.0, 5.0],
    "stuck_speed_mps": [0.0, 0.1],
}
SCENARIOS = ("circle-16", "random-20", "random-32")


def evaluate(task: tuple[str, object, int, int]) -> dict:
    key, value, episodes, seed = task
    policy = make_orca_tuned(**({key: value} if key else {}))
    row = {"param": key, "value": value}
    for name in SCENARIOS:
        agg = aggregate([run_scenario(name, policy, seed=seed + k).metrics for k in range(episodes)])
        row[name] = {m: round(agg[m], 3) for m in ("success_rate", "collision_rate", "timeout_rate", "time_spent_s")}
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--seed", type=int, default=1000, help="first tuning seed (keep clear of evaluation seeds)")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    tasks = [("", None, args.episodes, args.seed)] + [(k, v, args.episodes, args.seed) for k, vs in GRID.items() for v in vs]
    with mp.get_context("spawn").Pool(args.workers) as pool:
        for row in pool.imap(evaluate, tasks):
            print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
