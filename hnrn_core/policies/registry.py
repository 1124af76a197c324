"""Methods by name: `make_policy("hnrn")`. Entries import lazily so that an agent process
loading HNRN never imports torch, pyrvo or the other methods.

Each factory takes keyword options (e.g. `weights_dir`) and returns an object following
`hnrn_core.policies.base.Policy`, derived from `PolicyBase`.
"""

from __future__ import annotations

import importlib

from hnrn_core.errors import UserError

# name -> "module:factory"
METHODS: dict[str, str] = {
    "target": "hnrn_core.policies.target:TargetPolicy",
    "hnrn": "hnrn_core.policies.hnrn:make_hnrn",
    "ddpg": "hnrn_core.policies.hnrn:make_ddpg_only",
    "hnrn-paper": "hnrn_core.policies.hnrn:make_hnrn_paper",
    "hnrn-plus": "hnrn_core.policies.hnrn:make_hnrn_plus",
    "hnrn-scripted": "hnrn_core.policies.scripted:make_hnrn_scripted",
    "orca-paper": "hnrn_core.policies.orca:make_orca_paper",
    "orca-tuned": "hnrn_core.policies.orca:make_orca_tuned",
    "supervised": "hnrn_core.policies.supervised:make_supervised",
    "e2e-rl": "hnrn_core.policies.e2e_rl:make_e2e_rl",
    "two-stage": "hnrn_core.policies.two_stage:make_two_stage",
    "ddpg-hybrid": "hnrn_core.policies.two_stage:make_ddpg_hybrid",
}


def make_policy(name: str, **options):
    try:
        target = METHODS[name]
    except KeyError:
        raise UserError(f"unknown method {name!r}: use one of {', '.join(METHODS)}") from None
    module, _, factory = target.partition(":")
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as exc:
        raise UserError(f"method {name!r} is not available in this build ({exc.name} missing)") from exc
    return getattr(mod, factory)(**options)
