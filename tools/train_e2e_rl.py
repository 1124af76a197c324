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


def scenario_list(text: str) -> tuple[str, ...]:
    """--scenarios: comma-separated scenario names, each checked."""
    from hnrn_core.scenarios import parse_name

    scenarios = tuple(s.strip() for s in text.split(",") if s.strip())
    for s in scenarios:
        parse_name(s)
    return scenarios


def e2e_flags() -> dict:
    """How E2ETrainConfig's fields (and its PPOConfig's) appear as options where not
    `--field-name` with the field's type, default and docstring (hnrn_core/config_args.py); the
    actor's input and the reward are the baseline's, not options."""
    from hnrn_core.config_args import SKIP, Flag, comma_list

    return {
        "rows_per_iteration": Flag("--rows"),
        "scenarios": Flag(to_field=scenario_list, show=",".join,
                          help="comma-separated training layouts, drawn uniformly (default: %(default)s)"),
        "max_wall_s": Flag(help="stop, checkpoint and export after this much training wall time "
                                "(default: %(default)s = run all iterations)"),
        "weights_out": Flag("--weights-out", show=lambda _: default_weights_out(), help=(
            "exported numpy weights (default: %(default)s; '' = do not export; the shipped weights in "
            "hnrn_core/weights change only when named here)")),
        "hidden": comma_list(int, help="hidden layer sizes of actor and critic, comma-separated (default: %(default)s)"),
        "input": SKIP,
        "reward": SKIP,
    }


def add_arguments(p: argparse.ArgumentParser) -> None:
    from hnrn_core.config_args import add_config_arguments
    from hnrn_core.training.e2e_rl import E2ETrainConfig

    p.add_argument("--resume", action="store_true", help="continue from RUN_DIR/checkpoint.pt, appending to log.csv")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_config_arguments(p, E2ETrainConfig(), e2e_flags(), title="training (E2ETrainConfig, hnrn_core/training/e2e_rl.py)")


def run(args) -> int:
    from hnrn_core.config_args import config_from_args
    from hnrn_core.training.e2e_rl import E2ETrainConfig, train_e2e_rl

    cfg = config_from_args(E2ETrainConfig(), args, e2e_flags())
    if cfg.iterations < 1 or cfg.rows_per_iteration < 1 or cfg.worlds < 1:
        raise UserError("--iterations, --rows and --worlds must be >= 1")
    out = train_e2e_rl(cfg, resume=args.resume, progress=not args.no_progress)
    print(json.dumps(out, default=float))
    if cfg.weights_out:
        print(f"wrote {cfg.weights_out}")
    return 0


if __name__ == "__main__":  # `python -m tools.train_e2e_rl` is the same as `hnrn train e2e-rl ...`
    from tools.cli import main

    sys.exit(main(['train', 'e2e-rl', *sys.argv[1:]]))
