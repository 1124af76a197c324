"""`hnrn evaluate --lambda-study`: HNRN's HMM lambda_s against fixed values of lambda_s, with the
same actor and additions, on the same seeds, with 95 % confidence intervals.

What it answers: does the high level (the Gaussian HMM rating each robot's scan) add anything
over a constant weight of the avoidance in eq 9? Success rate: Wilson score interval over
episodes. Time spent (last arrival, successful episodes) and per-robot extra time: mean +-
1.96 standard errors (normal approximation over episodes).
"""

from __future__ import annotations

import json
import math
import sys
from concurrent.futures import ProcessPoolExecutor

Z95 = 1.959963984540054


def wilson(successes: float, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion."""
    if n == 0:
        return (float("nan"), float("nan"))
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (max(0.0, centre - half), min(1.0, centre + half))


def mean_interval(mean: float, std: float, n: int, z: float = Z95) -> tuple[float, float]:
    if n < 2 or not math.isfinite(mean):
        return (float("nan"), float("nan"))
    half = z * std / math.sqrt(n)
    return (mean - half, mean + half)


def _cell(job: tuple) -> dict:
    mode, scenario, episodes, seed, weights_dir, max_steps = job
    from threadpoolctl import threadpool_limits

    from tools.evaluate import evaluate_method

    options = {"lambda_mode": "rank"} if mode == "hmm" else {"lambda_mode": "fixed", "fixed_lambda": float(mode)}
    with threadpool_limits(1):
        res = evaluate_method("hnrn", scenario, episodes, seed, weights_dir=weights_dir, max_steps=max_steps, **options)
    n_ok = round(res["success_rate"] * episodes)
    row = {"lambda": mode, "scenario": scenario, "episodes": episodes, "seed": seed,
           "success_rate": res["success_rate"], "success_ci95": wilson(n_ok, episodes),
           "collision_rate": res["collision_rate"],
           "time_spent_s": res["time_spent_s"], "time_spent_ci95": mean_interval(res["time_spent_s"], res["time_spent_s_std"], n_ok),
           "extra_time_s": res["extra_time_s"], "extra_time_ci95": mean_interval(res["extra_time_s"], res["extra_time_s_std"], episodes),
           "recovery_share": res.get("recovery_share")}
    return row


def lambda_study(scenarios: list[str], modes: list[str], episodes: int, seed: int, workers: int,
                 weights_dir: str | None = None, max_steps: int | None = None, progress: bool = False) -> list[dict]:
    """One row per (scenario, lambda mode), in that order; `progress` draws a bar on stderr."""
    from tqdm import tqdm

    jobs = [(m, s, episodes, seed, weights_dir, max_steps) for s in scenarios for m in modes]
    with ProcessPoolExecutor(max_workers=max(1, workers)) as pool:
        cells = pool.map(_cell, jobs)
        return list(tqdm(cells, total=len(jobs), desc=f"lambda study ({episodes} episodes/cell)", unit="cell",
                         disable=not progress))


def markdown(rows: list[dict]) -> str:
    def ci(a, b, digits=2):
        return "n/a" if not (math.isfinite(a) and math.isfinite(b)) else f"[{a:.{digits}f}, {b:.{digits}f}]"

    lines = ["| scenario | lambda_s | success [95 % CI] | collision | time spent s [95 % CI] | extra time s [95 % CI] |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['scenario']} | {r['lambda']} | {r['success_rate']:.3f} {ci(*r['success_ci95'])} | "
                     f"{r['collision_rate']:.4f} | {r['time_spent_s']:.2f} {ci(*r['time_spent_ci95'])} | "
                     f"{r['extra_time_s']:.2f} {ci(*r['extra_time_ci95'])} |")
    return "\n".join(lines) + "\n"


def run_study(args) -> int:
    import os

    from hnrn_core.errors import UserError

    modes = [m.strip() for m in args.lambda_modes.split(",") if m.strip()]
    for m in modes:
        if m != "hmm":
            try:
                value = float(m)
            except ValueError:
                raise UserError(f"--lambda-modes: {m!r} is neither 'hmm' nor a number (e.g. hmm,1,3,5)") from None
            if not 1.0 <= value <= 10.0:
                raise UserError(f"--lambda-modes: fixed lambda_s {value} is outside the HMM's range 1..10")
    scenarios = [s.strip() for s in (args.scenarios or "circle-16,random-20,random-32").split(",") if s.strip()]
    workers = args.workers or os.cpu_count() or 1
    rows = lambda_study(scenarios, modes, args.episodes, args.seed, workers, args.weights_dir, args.max_steps,
                        progress=sys.stderr.isatty() or not getattr(args, "json", False))
    if args.json:
        print(json.dumps(rows))
    else:
        print(markdown(rows), end="")
    return 0
