"""The layouts DDPG trains on, the registry's scenarios (the dense training layouts `ring-N`,
`crossing-N`, `dense-N` and `parked-N` among them: hnrn_core/scenarios/training.py, so that short
episodes are full of encounters), and the checks of the comma-separated names the training
commands take."""

from __future__ import annotations

from hnrn_core.errors import UserError
from hnrn_core.scenarios import make_scenario
from hnrn_core.scenarios.base import Scenario


def _checked_names(text: str, what: str) -> list[str]:
    """The comma-separated names of `text`, each built once now (not minutes into a run)."""
    names = [s.strip() for s in text.split(",") if s.strip()]
    for name in names:
        try:
            training_scenario(name, 0)
        except (ValueError, UserError) as exc:
            raise UserError(f"bad {what} scenario {name!r}: {exc}") from None
    return names


def parse_scenario_mix(text: str) -> tuple[str, ...]:
    """A comma-separated training mix (`random-20,ring-8`), each name checked at once."""
    return tuple(_checked_names(text, "training"))


def parse_eval_scenarios(text: str) -> str:
    """The periodic evaluation's comma-separated scenarios (registry names, the training layouts
    among them), each checked at once."""
    names = _checked_names(text, "evaluation")
    if not names:
        raise UserError("--eval-scenarios is empty: name at least one scenario, e.g. random-20")
    return ",".join(names)


def training_scenario(name: str, seed: int) -> Scenario:
    """A registry scenario: an evaluation one or a training layout (hnrn_core/scenarios/training.py)."""
    return make_scenario(name, seed)
