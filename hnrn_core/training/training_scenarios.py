"""The layouts DDPG trains on, the registry's scenarios (the dense training layouts `ring-N`,
`crossing-N`, `dense-N` and `parked-N` among them: hnrn_core/scenarios/training.py, so that short
episodes are full of encounters), and the checks of the comma-separated names the training
commands take."""

from __future__ import annotations

from hnrn_core.errors import UserError
from hnrn_core.scenarios import make_scenario
from hnrn_core.scenarios.base import Scenario


def parse_scenario_mix(text: str) -> tuple[str, ...]:
    """A comma-separated training mix (`random-20,ring-8`), each name checked at once."""
    mix = tuple(s.strip() for s in text.split(",") if s.strip())
    for s in mix:
        try:
            training_scenario(s, 0)
        except (ValueError, UserError) as exc:
            raise UserError(f"bad training scenario {s!r}: {exc}") from None
    return mix


def parse_eval_scenarios(text: str) -> str:
    """The periodic evaluation's comma-separated scenarios (registry names or the training layouts
    of `training_scenario`), each checked now (not at the first evaluation, minutes into a run)."""
    names = [s.strip() for s in text.split(",") if s.strip()]
    if not names:
        raise UserError("--eval-scenarios is empty: name at least one scenario, e.g. random-20")
    for name in names:
        try:
            training_scenario(name, 0)
        except (ValueError, UserError) as exc:
            raise UserError(f"bad evaluation scenario {name!r}: {exc}") from None
    return ",".join(names)


def training_scenario(name: str, seed: int) -> Scenario:
    """A registry scenario: an evaluation one or a training layout (hnrn_core/scenarios/training.py)."""
    return make_scenario(name, seed)
