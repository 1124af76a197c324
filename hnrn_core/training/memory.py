"""The shipped `hnrn` actor's training recipe: the memory actor inside the deployed fused loop.

1. Start: DAgger of ORCA's crossings into the actor's part of eq 9 (`distill.py` says why).
2. Then DDPG on the fused policy's own roll-outs, anchored to the distilled actor (TD3+BC style:
   the anchor keeps it near what is known to work unless the critic clearly prefers otherwise).

The reward (`memory_reward`): progress (2.5 per metre gained towards the target), +15 on arrival
(which ends the robot's episode) and the collision penalty (terminal). Why not the paper's
collision-only reward here: with the target command in the actor's input, the actor *is* the
part of eq 9 that decides how fast a robot gets past a neighbour; the collision-only reward
values standing still in front of it as much as passing it, which is what made the paper's
hierarchy slow and stall-prone. The paper's reward and its scan-only actor stay as the
`hnrn-paper` method.
"""

from __future__ import annotations

from dataclasses import replace

from hnrn_core.policies.approach import ClearApproach
from hnrn_core.policies.hnrn import LAMBDA_MAX, HNRNPolicy
from hnrn_core.policies.safety import SpeedGuard
from hnrn_core.training.hybrid_reward import HybridReward

VARIANTS = ("hnrn", "plus", "memory")


def memory_reward(collision_penalty: float) -> HybridReward:
    """Progress + arrival + `collision_penalty` (the hybrid reward's terms, our penalty)."""
    return replace(HybridReward(), collision=float(collision_penalty))


def memory_student(actor, hazard, lambda_mode: str = "rank", **kw) -> HNRNPolicy:
    """The deployed `hnrn` around `actor` without its stall recovery: HMM lambda_s (capped), clear
    approach, speed guard with its front limit. Training roll-outs and the periodic evaluation
    run this, so the actor learns what its commands do through the guard."""
    return HNRNPolicy(actor, hazard, lambda_mode=lambda_mode, lambda_max=LAMBDA_MAX, approach=ClearApproach(),
                      guard=SpeedGuard(side=False, front=True), **kw)


def distill_orca(agent, hazard, cfg, log=None) -> dict:
    """Step 1 of the recipe on `agent` (TrainConfig `cfg`: its scenario mix, prior_episodes per
    round, prior_updates per fit, seed); returns the MANIFEST's prior_fit entry."""
    from hnrn_core.training.training_scenarios import training_scenario
    from hnrn_core.training.distill import DistillConfig, distill

    mix = cfg.scenario_mix
    dcfg = DistillConfig(rounds=cfg.prior_rounds, episodes=cfg.prior_episodes, fit_updates=cfg.prior_updates)
    fit = distill(agent, lambda actor: memory_student(actor, hazard, cfg.lambda_mode),
                  lambda e, seed: training_scenario(mix[e % len(mix)], seed), dcfg, cfg.seed + 11, log)
    return {"prior": "orca", "rows": fit.rows, "episodes": fit.episodes, "mse": fit.mse, "rounds": fit.rounds}
