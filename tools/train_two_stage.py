"""`hnrn train two-stage`: the two-stage DRL baseline (SPEC 3 (b)), i.e. `hnrn train ddpg
--regime two-stage`: a target-aware DDPG actor trained first obstacle-free with a target, then
in the multi-robot worlds, hybrid reward. Same options as `hnrn train ddpg`, plus the stage split."""

from __future__ import annotations


def add_arguments(p) -> None:
    from hnrn_core.training.regimes import STAGE1_FRACTION, STAGE1_WORLDS
    from tools.train_ddpg import add_arguments as ddpg_arguments

    ddpg_arguments(p)
    p.set_defaults(regime="two-stage", run_dir="runs/two-stage")
    p.add_argument("--stage1-fraction", type=float, default=STAGE1_FRACTION,
                   help="share of --updates spent in the obstacle-free first stage (default: %(default).3f)")
    p.add_argument("--stage1-worlds", type=int, default=STAGE1_WORLDS,
                   help="single-robot worlds stepped side by side in stage 1 (default: %(default)s)")


def run(args) -> int:
    from hnrn_core.training.regimes import train_regime

    args.regime = "two-stage"
    return train_regime(args)
