"""`hnrn evaluate`: run E seeded episodes (seeds S, S+1, ...) of one method on one scenario and
print the navigation metrics (mean and std; hnrn_core/metrics.py), as JSON (`--json`) or a table. `--table` hands
over to the whole Table 2 sweep (tools.table)."""

from __future__ import annotations

import argparse
import json
import sys

METRIC_ROWS = ("success_rate", "collision_rate", "timeout_rate", "robot_success_rate", "time_spent_s",
               "path_length_m", "extra_time_s", "mean_speed_mps", "extra_distance_m")


def evaluate_method(method: str, scenario: str, episodes: int, seed: int, progress: bool = False,
                    max_steps: int | None = None, **policy_options) -> dict:
    """metrics.aggregate over episodes with seeds seed..seed+episodes-1, plus method and scenario.
    Options left None are not passed to the method's factory."""
    from threadpoolctl import threadpool_limits
    from tqdm import tqdm

    from hnrn_core.errors import UserError
    from hnrn_core.metrics import aggregate
    from hnrn_core.policies.registry import make_policy
    from hnrn_core.rollout import run_episode
    from hnrn_core.scenarios import make_scenario
    from hnrn_core.world import World

    if episodes < 1:
        raise UserError(f"--episodes must be at least 1, got {episodes}")
    make_scenario(scenario, seed)  # a bad name fails before the policy loads
    options = {k: v for k, v in policy_options.items() if v is not None}
    try:
        policy = make_policy(method, **options)
    except TypeError as exc:
        raise UserError(f"method {method!r} does not take options {sorted(options)}: {exc}") from None
    results = []
    with threadpool_limits(1):  # small matrices; BLAS threads only fight the other processes
        for e in tqdm(range(episodes), desc=f"{method} {scenario}", unit="ep", disable=not progress, file=sys.stderr):
            s = seed + e
            world = World(make_scenario(scenario, s))
            results.append(run_episode(world, policy, seed=s, max_steps=max_steps).metrics)
    out = aggregate(results)
    engagement = policy.engagement
    if engagement is not None:  # HNRN: how often each of our additions engaged
        out.update(engagement.shares())
    out.update(method=method, scenario=scenario, seed=seed, options=options)
    return out


def add_arguments(p) -> None:
    p.add_argument("--method", default="hnrn", help="method name from the registry (hnrn, ddpg, target, orca-paper, ...); default %(default)s")
    p.add_argument("--scenario", default="random-20", help="scenario name, e.g. circle-16, random-32 (default: %(default)s)")
    p.add_argument("--episodes", type=int, default=100, help="episodes (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="seed of the first episode; then S+1, S+2, ... (default: %(default)s)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    p.add_argument("--lambda-mode", choices=["rank", "expected", "fixed"], default=None,
                   help="HNRN hazard coefficient: rank of the MAP state (default), expected rank, or fixed")
    p.add_argument("--fixed-lambda", type=float, default=None, help="lambda_s when --lambda-mode fixed (1..10)")
    p.add_argument("--weights-dir", default=None, help="weights directory (default: the shipped hnrn_core/weights)")
    p.add_argument("--no-recovery", dest="recovery", action="store_false", default=None,
                   help="HNRN without the stall recovery (ours; hnrn_core/policies/recovery.py)")
    p.add_argument("--recovery-mode", choices=["full", "quick", "side", "window"], default=None,
                   help="HNRN stall recovery: full (hnrn's default: a robot standing still 4.5 s is stalled, turns in "
                        "place and detours along the free corridor nearest its target), quick (the same from 3 s; "
                        "hnrn-plus's and hnrn-scripted's default), side (the detour perpendicular to the target "
                        "bearing) or window (stalled by 8 s without progress only, no turn in place)")
    p.add_argument("--no-approach", dest="approach", action="store_false", default=None,
                   help="HNRN without the clear approach (ours; hnrn_core/policies/approach.py: lambda_s 1 where "
                        "the straight way to a target under 3 m is free)")
    p.add_argument("--no-guard", dest="guard", action="store_false", default=None,
                   help="HNRN without the speed guard (ours; hnrn_core/policies/safety.py: reverse and side limits)")
    p.add_argument("--front-guard", action=argparse.BooleanOptionalAction, default=None,
                   help="HNRN speed guard's front limit (ours; default on for hnrn: no laser return ahead comes within "
                        "the robot's radius + 0.12 m during a step)")
    p.add_argument("--side-guard", action=argparse.BooleanOptionalAction, default=None,
                   help="HNRN speed guard's side limit (ours; default on for hnrn-plus, off for hnrn)")
    p.add_argument("--lambda-max", type=float, default=None,
                   help="HNRN cap on the HMM's lambda_s (ours; default 5 for hnrn, 6 for hnrn-plus; 10 = the paper's full range)")
    p.add_argument("--max-steps", type=int, default=None, help="step cap (default: 60 s = 600 steps, the evaluation cap)")
    p.add_argument("--table", action="store_true", help="run the whole Table 2 sweep instead (tools.table)")
    p.add_argument("--lambda-study", action="store_true",
                   help="HNRN's HMM lambda_s against fixed lambda_s on the same seeds, with 95 %% confidence intervals "
                        "(--scenarios, default circle-16,random-20,random-32; --lambda-modes; --episodes; --seed)")
    p.add_argument("--lambda-modes", default="hmm,1,2,3,4,5",
                   help="--lambda-study: 'hmm' and fixed values of lambda_s to compare (default: %(default)s)")
    from tools.table import add_table_arguments  # --methods, --scenarios, --beyond, --out-dir, ... (D1)

    add_table_arguments(p)


def run(args) -> int:
    from hnrn_core.errors import UserError

    if args.lambda_study:
        from tools.lambda_study import run_study

        return run_study(args)
    if args.table:
        try:
            from tools.table import run_table
        except ModuleNotFoundError as exc:
            raise UserError(f"--table needs tools.table, not in this build ({exc.name} missing)") from exc
        return int(run_table(args) or 0)
    if args.fixed_lambda is not None and args.lambda_mode is None:
        args.lambda_mode = "fixed"
    res = evaluate_method(args.method, args.scenario, args.episodes, args.seed, progress=not args.json,
                          max_steps=args.max_steps, lambda_mode=args.lambda_mode, fixed_lambda=args.fixed_lambda,
                          weights_dir=args.weights_dir, recovery=args.recovery, guard=args.guard,
                          lambda_max=args.lambda_max, side_guard=args.side_guard, front_guard=args.front_guard,
                          recovery_mode=args.recovery_mode,
                          approach=args.approach)
    if args.json:
        # strict JSON: undefined means (e.g. time of failed episodes) become null, not NaN
        clean = {k: (None if isinstance(v, float) and v != v else v) for k, v in res.items()}
        print(json.dumps(clean, sort_keys=True))
        return 0
    opts = " ".join(f"{k}={v}" for k, v in res["options"].items())
    print(f"{res['method']} on {res['scenario']}: {res['episodes']} episodes, seeds {res['seed']}..{res['seed'] + res['episodes'] - 1} {opts}")
    print(f"{'metric':<20}{'mean':>10}{'std':>10}")
    for k in METRIC_ROWS:
        print(f"{k:<20}{res[k]:>10.3f}{res[k + '_std']:>10.3f}")
    shares = [k for k in ("recovery_share", "approach_share", "guard_share") if k in res]
    if shares:
        print("additions engaged (share of active robot-steps): "
              + ", ".join(f"{k.removesuffix('_share')} {res[k]:.3f}" for k in shares))
    return 0
