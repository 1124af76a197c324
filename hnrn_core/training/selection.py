"""Which actor a training run exports (`hnrn train ddpg --select`).

A run ends with two candidates: its best actor (in-process the best periodic evaluation; in a
fleet the actor the agents run, each of which beat the one before on a publication check) and
its last one. Both choices are made on small evaluations of the policy *without* its stall
recovery (5 episodes of each evaluation scenario, so that the learned parts are judged), and such
an evaluation need not rank two actors the way the deployed policy, recovery included, does
(docs/benchmarks.md, Learning, measures it on four fleet runs). `compare` (the default) therefore
decides at the end, on the policy that will run
the actor: both candidates, every addition on, on `episodes` fresh episodes of each evaluation
scenario, ordered by episode success, then robots home, then the sooner last arrival; a tie keeps
the best actor. The seeds (SELECT_SEED on) are apart from the periodic evaluation's (10 000 on),
the publication checks' (1 000 000 on), Table 2's (0-99) and the seed sets the project decides
and confirms on (20 000 and 90 000 on).
"""

from __future__ import annotations

import math
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from hnrn_core.training.periodic_eval import evaluation_key, evaluation_summary

SELECT_SEED = 50_000
SELECT_EPISODES = 40
"""Episodes of each evaluation scenario per candidate: 120 with the recipes' three scenarios,
about a minute per candidate on this machine's one core, and enough to tell a 0.95 actor from a
0.99 one at random-32 more often than not (the choice is a draw, only a better-informed one)."""

DEPLOYED_METHOD = {"memory": ("hnrn", "actor.npz"), "hnrn": ("hnrn-paper", "actor_paper.npz"),
                   "plus": ("hnrn-plus", "actor_plus.npz")}
"""variant -> (the registry method that runs its actor, the actor's file name there)."""


def selection_key(summary: dict) -> tuple[float, float, float]:
    """Episode success, robots home, then minus the mean last arrival (s; -inf without a success)."""
    t = summary["time_spent_s"]
    return *evaluation_key(summary), -t if math.isfinite(t) else -math.inf


@dataclass
class Choice:
    chosen: str
    """The file name of the candidate exported."""
    rule: str
    keys: dict[str, list[float]]
    """{candidate file: [success, robots home, mean last arrival s]} (empty unless compared)."""
    seed: int | None = None
    episodes: int | None = None
    scenarios: str | None = None

    def record(self) -> dict:
        """What MANIFEST.json and the run's summary keep of the choice."""
        out = {"rule": self.rule, "chosen": self.chosen}
        if self.keys:
            out.update(keys=self.keys, seed=self.seed, episodes=self.episodes, scenarios=self.scenarios)
        return out


def evaluate_deployed(actor_path: Path, variant: str, hmm_path: Path, scenarios: str, episodes: int,
                      seed: int = SELECT_SEED, on_episode: Callable[[], None] | None = None) -> dict:
    """`aggregate` metrics of the variant's deployed method (registry defaults: every addition on)
    with the actor at `actor_path`, `episodes` of each comma-separated scenario, seeds seed on."""
    from hnrn_core.policies.registry import make_policy

    method, actor_name = DEPLOYED_METHOD[variant]
    with tempfile.TemporaryDirectory(prefix="hnrn-select-") as tmp:
        shutil.copy(hmm_path, Path(tmp) / "hmm.npz")
        shutil.copy(actor_path, Path(tmp) / actor_name)
        policy = make_policy(method, weights_dir=tmp)
    return evaluation_summary(policy, scenarios, episodes, seed, on_episode)


def choose_export(run_dir: Path, rule: str, variant: str, hmm_path: Path, scenarios: str,
                  episodes: int = SELECT_EPISODES, seed: int = SELECT_SEED,
                  on_episode: Callable[[], None] | None = None) -> Choice:
    """The actor file of `run_dir` to export by `rule`: 'best' (actor_best.npz when the run has
    one), 'final' (actor_final.npz) or 'compare' (the better of the two on `evaluate_deployed`)."""
    best, final = run_dir / "actor_best.npz", run_dir / "actor_final.npz"
    if rule == "final" or not best.exists():
        return Choice(final.name, rule, {})
    if rule == "best" or best.read_bytes() == final.read_bytes():
        return Choice(best.name, rule, {})
    if rule != "compare":
        raise ValueError(f"unknown selection rule {rule!r}")
    keys = {p.name: list(selection_key(evaluate_deployed(p, variant, hmm_path, scenarios, episodes, seed, on_episode)))
            for p in (best, final)}
    chosen = final.name if tuple(keys[final.name]) > tuple(keys[best.name]) else best.name
    return Choice(chosen, rule, keys, seed, episodes, scenarios)
