"""`hnrn train supervised`: roll out an ORCA teacher, fit the supervised baseline, write
supervised.npz (+ MANIFEST entry with this command line and seed) to the run's weights folder,
CSV log and PNG curves."""

from __future__ import annotations

import time
from pathlib import Path

DEFAULT_SCENARIOS = "circle-4,circle-8,circle-16,random-8,random-20,random-32"
DEFAULT_OUT = "runs/supervised/weights"
"""A run folder: a training run never overwrites the shipped weights unless told to."""


def add_arguments(p) -> None:
    p.add_argument("--seed", type=int, default=0, help="seed of demonstrations, split and init (default: %(default)s)")
    p.add_argument("--teacher", default="orca-paper", choices=("orca-paper", "orca-tuned"),
                   help="ORCA configuration to imitate (default: %(default)s, the paper's)")
    p.add_argument("--scenarios", default=DEFAULT_SCENARIOS, help="comma-separated demonstration scenarios (default: %(default)s)")
    p.add_argument("--episodes", type=int, default=20, help="demonstration episodes per scenario (default: %(default)s)")
    p.add_argument("--max-steps", type=int, default=400, help="step cap per demonstration episode (default: %(default)s)")
    p.add_argument("--epochs", type=int, default=30, help="training epochs (default: %(default)s)")
    p.add_argument("--hidden", default="128,128", help="hidden layer widths (default: %(default)s)")
    p.add_argument("--lr", type=float, default=1e-3, help="Adam learning rate (default: %(default)s)")
    p.add_argument("--batch", type=int, default=512, help="minibatch size (default: %(default)s)")
    p.add_argument("--eval-every", type=int, default=10, help="epochs between random-20 evaluations (default: %(default)s)")
    p.add_argument("--eval-episodes", type=int, default=4, help="random-20 episodes per evaluation (default: %(default)s)")
    p.add_argument("--out", default=DEFAULT_OUT, help="weights directory (default: %(default)s; the shipped weights in "
                                                 "hnrn_core/weights change only when named here)")
    p.add_argument("--log-dir", default="runs/supervised", help="CSV log and PNG curves go here (default: %(default)s)")


def run(args) -> int:
    import numpy as np
    from tqdm import tqdm

    from hnrn_core.errors import UserError
    from hnrn_core.metrics import aggregate
    from hnrn_core.policies.numpy_actor import NumpyActor
    from hnrn_core.policies.registry import make_policy
    from hnrn_core.policies.supervised import WEIGHTS_FILE, SupervisedPolicy
    from hnrn_core.rollout import run_scenario
    from hnrn_core.scenarios import make_scenario
    from hnrn_core.training.logs import CsvLog, plot_curves, record_manifest
    from hnrn_core.training.supervised import FitConfig, collect_demonstrations, fit_mlp

    t0 = time.time()
    scenarios = [s.strip() for s in args.scenarios.split(",") if s.strip()]
    for s in scenarios:
        make_scenario(s, 0)  # fail early on a bad name
    try:
        hidden = tuple(int(h) for h in args.hidden.split(",") if h.strip())
    except ValueError:
        raise UserError(f"--hidden must be comma-separated integers, got {args.hidden!r}") from None
    if args.epochs < 1 or args.episodes < 1:
        raise UserError("--epochs and --episodes must be at least 1")
    out = Path(args.out or DEFAULT_OUT)
    out.mkdir(parents=True, exist_ok=True)
    log_dir = Path(args.log_dir)
    log_dir.mkdir(parents=True, exist_ok=True)

    teacher = make_policy(args.teacher)
    with tqdm(total=len(scenarios) * args.episodes, desc=f"demonstrations ({args.teacher})", unit="ep") as bar:
        demos = collect_demonstrations(teacher, scenarios, args.episodes, args.seed, args.max_steps, bar)
    print(f"collected {len(demos.features)} (scan, target) -> command rows from {demos.episodes} episodes "
          f"(teacher success rate {demos.teacher_success_rate:.3f})")

    log = CsvLog(log_dir / "supervised.csv")
    t_fit = time.time()

    def on_epoch(epoch, updates, train_loss, val_loss, params):
        success = float("nan")
        if (epoch + 1) % args.eval_every == 0 or epoch + 1 == args.epochs:
            policy = SupervisedPolicy(NumpyActor.from_params(params))
            eps = [run_scenario("random-20", policy, seed=20_000 + k).metrics for k in range(args.eval_episodes)]
            success = aggregate(eps)["success_rate"]
        # actor_loss = training MSE, critic_loss = validation MSE (no critic in supervised learning)
        log.write(update=updates, wall_s=time.time() - t_fit, actor_loss=train_loss, critic_loss=val_loss,
                  reward=float("nan"), eval_success_rate=success)

    config = FitConfig(hidden=hidden, lr=args.lr, batch=args.batch, epochs=args.epochs)
    with tqdm(total=args.epochs, desc="fit MLP", unit="epoch") as bar:
        params = fit_mlp(demos, config, args.seed, on_epoch, bar)
    np.savez(out / WEIGHTS_FILE, **params)
    plot_curves(log.path, log_dir / "supervised.png", "supervised baseline (imitating " + args.teacher + ")")
    wall = time.time() - t0
    record_manifest(out, [WEIGHTS_FILE], args.seed, wall, {
        "teacher": args.teacher, "rows": int(len(demos.features)), "teacher_success_rate": demos.teacher_success_rate,
        "scenarios": scenarios, "episodes_per_scenario": args.episodes,
    })
    print(f"wrote {out / WEIGHTS_FILE} ({(out / WEIGHTS_FILE).stat().st_size} bytes), log {log.path} ({wall:.1f} s)")
    return 0
