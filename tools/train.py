"""`hnrn train MODEL ...`: one sub-command per model, each in its own module (imported only when
run): `hmm` and `ddpg` (HNRN's hazard evaluator and collision actor), `supervised`, `e2e-rl`,
`two-stage` (the baselines)."""

from __future__ import annotations

import importlib
import sys

from hnrn_core.errors import UserError

# (name, module, help); each module provides add_arguments(parser) and run(args)
MODELS: list[tuple[str, str, str]] = [
    ("hmm", "tools.train_hmm", "fit the HNRN hazard evaluator (Gaussian HMM, 10 states) on roll-out scans"),
    ("ddpg", "tools.train_ddpg", "train the HNRN collision-avoidance actor (DDPG; in-process, or --distributed over agent processes)"),
    ("supervised", "tools.train_supervised", "train the supervised baseline (imitate ORCA)"),
    ("e2e-rl", "tools.train_e2e_rl", "train the end-to-end RL baseline (Long et al. 2018)"),
    ("two-stage", "tools.train_two_stage", "train the two-stage DRL baseline"),
]


def add_arguments(parser) -> None:
    sub = parser.add_subparsers(dest="model", metavar="MODEL")
    wanted = sys.argv[2] if len(sys.argv) > 2 else None
    parser.set_defaults(_train_modules={})
    for name, module, help_text in MODELS:
        p = sub.add_parser(name, help=help_text, description=help_text)
        if name == wanted:
            try:
                mod = importlib.import_module(module)
            except ModuleNotFoundError as exc:
                if exc.name == module:
                    raise UserError(f"`hnrn train {name}` is not available in this build ({module} missing)") from exc
                raise
            mod.add_arguments(p)
            parser.set_defaults(_train_modules={name: mod})


def run(args) -> int:
    if not getattr(args, "model", None):
        raise UserError("say which model to train: hnrn train {" + ",".join(m[0] for m in MODELS) + "} (see --help)")
    return int(args._train_modules[args.model].run(args) or 0)
