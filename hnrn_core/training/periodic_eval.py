"""The periodic evaluation of a training run: the full HNRN policy around the actor being
trained, on seeds apart from the final evaluation's; the best actor is chosen by it."""

from __future__ import annotations

from typing import Callable

from hnrn_core.metrics import aggregate
from hnrn_core.policies.hazard import HazardModel
from hnrn_core.policies.hnrn import LAMBDA_MAX, PLUS_LAMBDA_MAX, HNRNPlusPolicy, HNRNPolicy, additions
from hnrn_core.policies.numpy_actor import NumpyActor
from hnrn_core.rollout import run_episode
from hnrn_core.training.memory import memory_student
from hnrn_core.training.training_scenarios import training_scenario
from hnrn_core.world import World


def evaluation_summary(policy, scenario: str, episodes: int, seed: int = 10_000,
                       on_episode: Callable[[], None] | None = None) -> dict:
    """`aggregate` metrics of `episodes` of each scenario of the comma-separated `scenario`, pooled,
    seeds seed, seed+1, ... (the periodic evaluation: distinct from the final evaluation's 0-99).
    `on_episode` is called after each episode (a progress bar)."""
    names = [s.strip() for s in scenario.split(",") if s.strip()]
    results = []
    for name in names:
        for e in range(episodes):
            results.append(run_episode(World(training_scenario(name, seed + e)), policy, seed=seed + e).metrics)
            if on_episode is not None:
                on_episode()
    return aggregate(results)


def evaluation_key(summary: dict) -> tuple[float, float]:
    """How evaluations of two actors are ordered: episode success first, then the fraction of
    robots that arrived (while no episode brings every robot home, success alone cannot tell
    actors apart). The best-actor choice and the fleet's publication check both use it."""
    return float(summary["success_rate"]), float(summary["robot_success_rate"])


def make_eval_fn(hazard: HazardModel | None, scenario: str, episodes: int, seed: int = 10_000,
                 lambda_mode: str = "rank", variant: str = "hnrn", with_additions: bool = False) -> Callable[[NumpyActor], dict]:
    """The full HNRN policy with a given actor, through `evaluation_summary`: the paper's
    hierarchy, or with `with_additions` the deployed one (`hnrn_core.policies.hnrn.additions`:
    stall recovery, speed guard, lambda_s cap; hnrn-plus also with the guard's side limit), so
    that the best-actor choice is made on the policy that will run it."""

    def fn(actor: NumpyActor, seed: int = seed) -> dict:
        # `seed` other than the run's: the fleet's publication check (services/fleet_sampler.py)
        if variant == "memory":
            # the deployed `hnrn` without its stall recovery: the best actor is the one that
            # resolves encounters itself
            pol = memory_student(actor, hazard, lambda_mode)
            return evaluation_summary(pol, scenario, episodes, seed)
        plus = variant == "plus"
        extra = additions(side_guard=plus, lambda_max=PLUS_LAMBDA_MAX if plus else LAMBDA_MAX) if with_additions else {}
        pol = (HNRNPlusPolicy if plus else HNRNPolicy)(actor, hazard, lambda_mode=lambda_mode, **extra)
        return evaluation_summary(pol, scenario, episodes, seed)

    return fn
