"""`hnrn train two-stage`: the paper's two-stage DRL baseline, i.e. `hnrn train ddpg
--regime two-stage`: a target-aware DDPG actor trained first obstacle-free with a target, then
in the multi-robot worlds, hybrid reward. Same options as `hnrn train ddpg`, plus the stage split."""

from __future__ import annotations

DEFAULT_OUT = "runs/two-stage/weights"
"""A run folder: a training run never overwrites the shipped weights unless told to."""


def add_arguments(p) -> None:
    from hnrn_core.training.regimes import STAGE1_FRACTION, STAGE1_WORLDS
    from tools.train_ddpg import add_arguments as ddpg_arguments

    ddpg_arguments(p)
    p.set_defaults(regime="two-stage", run_dir="runs/two-stage", out=DEFAULT_OUT)
    for action in p._actions:  # the ddpg options' help names ddpg's default folder
        if action.dest == "out":
            action.help = ("weights directory (default: %(default)s; the shipped weights in hnrn_core/weights change "
                           "only when named here); 'none' to skip export")
    p.add_argument("--stage1-fraction", type=float, default=STAGE1_FRACTION,
                   help="share of --updates spent in the obstacle-free first stage (default: %(default).3f)")
    p.add_argument("--stage1-worlds", type=int, default=STAGE1_WORLDS,
                   help="single-robot worlds stepped side by side in stage 1 (default: %(default)s)")


def run(args) -> int:
    from hnrn_core.training.regimes import train_regime
    from tools.train_ddpg import regime_config

    args.regime = "two-stage"
    return train_regime(args, regime_config(args))
