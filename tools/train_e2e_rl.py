"""`hnrn train e2e-rl`: the end-to-end RL baseline (Long et al. 2018 style), PPO on the hybrid
reward. Thin CLI over `hnrn_core.training.e2e_rl`; also `python -m tools.train_e2e_rl ...`."""

from __future__ import annotations

import argparse
import json
import sys

from hnrn_core.errors import UserError


def default_weights_out() -> str:
    """In the run folder: a training run never overwrites the shipped weights unless told to."""
    from hnrn_core.policies.e2e_rl import WEIGHTS_FILE

    return f"runs/e2e-rl/weights/{WEIGHTS_FILE}"


def add_arguments(p: argparse.ArgumentParser) -> None:
    from hnrn_core.training.e2e_rl import E2ETrainConfig

    d = E2ETrainConfig()
    p.add_argument("--seed", type=int, default=d.seed, help="seeds torch, the sampler and the training layouts")
    p.add_argument("--iterations", type=int, default=d.iterations, help="PPO iterations (batch + epochs of updates)")
    p.add_argument("--rows", type=int, default=d.rows_per_iteration, help="robot-steps collected per iteration")
    p.add_argument("--worlds", type=int, default=d.worlds, help="worlds stepped side by side")
    p.add_argument("--scenarios", default=",".join(d.scenarios), help="comma-separated training layouts, drawn uniformly")
    p.add_argument("--episode-cap", type=int, default=d.episode_cap, help="training step cap per episode (0.1 s steps)")
    p.add_argument("--lr", type=float, default=d.ppo.lr, help="Adam learning rate")
    p.add_argument("--epochs", type=int, default=d.ppo.epochs, help="PPO passes per batch")
    p.add_argument("--minibatch", type=int, default=d.ppo.minibatch, help="rows per gradient step")
    p.add_argument("--max-wall-s", type=float, default=d.max_wall_s,
                   help="stop, checkpoint and export after this much training wall time (0 = run all iterations)")
    p.add_argument("--eval-every", type=int, default=d.eval_every, help="iterations between random-20 evaluations")
    p.add_argument("--eval-episodes", type=int, default=d.eval_episodes, help="episodes per periodic evaluation")
    p.add_argument("--checkpoint-every", type=int, default=d.checkpoint_every, help="iterations between checkpoints")
    p.add_argument("--run-dir", default=d.run_dir, help="where log.csv, curves.png and checkpoint.pt go")
    p.add_argument("--weights-out", default=default_weights_out(),
                   help="exported numpy weights (default: %(default)s; '' = do not export; the shipped weights in "
                        "hnrn_core/weights change only when named here)")
    p.add_argument("--resume", action="store_true", help="continue from RUN_DIR/checkpoint.pt, appending to log.csv")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args) -> int:
    from hnrn_core.scenarios import parse_name
    from hnrn_core.training.e2e_rl import E2ETrainConfig, train_e2e_rl
    from hnrn_core.training.ppo import PPOConfig

    scenarios = tuple(s.strip() for s in args.scenarios.split(",") if s.strip())
    for s in scenarios:
        parse_name(s)
    if args.iterations < 1 or args.rows < 1 or args.worlds < 1:
        raise UserError("--iterations, --rows and --worlds must be >= 1")
    cfg = E2ETrainConfig(seed=args.seed, iterations=args.iterations, rows_per_iteration=args.rows, worlds=args.worlds,
                         scenarios=scenarios, episode_cap=args.episode_cap, eval_every=args.eval_every, max_wall_s=args.max_wall_s,
                         eval_episodes=args.eval_episodes, checkpoint_every=args.checkpoint_every, run_dir=args.run_dir,
                         weights_out=args.weights_out,
                         ppo=PPOConfig(lr=args.lr, epochs=args.epochs, minibatch=args.minibatch))
    out = train_e2e_rl(cfg, resume=args.resume, progress=not args.no_progress)
    print(json.dumps(out, default=float))
    if args.weights_out:
        print(f"wrote {args.weights_out}")
    return 0


if __name__ == "__main__":  # `python -m tools.train_e2e_rl` is the same as `hnrn train e2e-rl ...`
    from tools.cli import main

    sys.exit(main(['train', 'e2e-rl', *sys.argv[1:]]))
