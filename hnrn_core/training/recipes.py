"""What each shipped actor was trained with, as TrainConfig values: `hnrn train ddpg` starts from
the recipe of its `--variant` (the shipped `hnrn` actor's by default) and the options given on the
command line replace single fields of it.

Why recipes rather than TrainConfig's defaults: the three actors differ in most of their
settings (the memory actor distils ORCA and trains with a progress reward, the paper's actor
imitates a scripted avoidance and trains on collisions alone), so no one set of defaults serves
them all, and a roboticist who runs `hnrn train ddpg` (in-process or `--distributed`) should get
the policy that ships, not a toy. TrainConfig() stays the neutral base the recipes and the Fig 4
regimes start from. `hnrn_core/weights/MANIFEST.json` records each actor's command in full;
tests/core/test_train_cli.py checks that every recorded command is its variant's recipe.
"""

from __future__ import annotations

from dataclasses import replace

from hnrn_core.training.ddpg_loop import TrainConfig

RING_AND_CROWD_MIX = ("ring-2", "ring-4", "ring-8", "ring-12", "random-20", "random-24", "random-32", "dense-16",
                      "parked-8", "parked-16")
"""The memory actor's layouts: head-on rings of 2-12 robots (passing), random crowds of 20-32,
a dense start, and crowds with robots parked on their goals (what an arrived robot looks like)."""

PAPER_MIX = TrainConfig().scenario_mix + ("ring-2", "ring-3", "ring-4")
"""The scan-only actors' layouts (hnrn-paper's and hnrn-plus'): TrainConfig's mix and small head-on rings."""

RECIPES: dict[str, tuple[dict, dict]] = {
    "memory": ({"variant": "memory", "prior": "orca", "prior_rounds": 6, "prior_episodes": 32, "prior_updates": 3000,
                "critic_warmup": 3000, "scenario_mix": RING_AND_CROWD_MIX, "noise": 0.15, "noise_final": 0.05,
                "noise_correlation": 0.9, "world_steps": 150, "updates_per_step": 2, "updates": 200_000,
                "max_wall_s": 1700.0, "eval_every": 4000, "eval_episodes": 5,
                "eval_scenario": "circle-16,random-20,random-32", "collision_penalty": -50.0, "checkpoint_every": 8000},
               {"anchor_weight": 0.3, "hidden": (256, 256)}),
    "hnrn": ({"variant": "hnrn", "prior": "corridor", "critic_warmup": 5000, "scenario_mix": PAPER_MIX, "noise": 0.3,
              "noise_final": 0.1, "noise_correlation": 0.9, "world_steps": 150, "updates_per_step": 2,
              "updates": 120_000, "max_wall_s": 1500.0, "eval_every": 10_000, "eval_episodes": 10,
              "eval_scenario": "circle-16,random-20,random-32", "collision_penalty": -30.0},
             {"anchor_weight": 0.3, "action_l2": 0.05}),
    "plus": ({"variant": "plus", "scenario_mix": PAPER_MIX, "noise": 0.5, "noise_final": 0.2, "noise_correlation": 0.9,
              "world_steps": 150, "updates_per_step": 2, "updates": 300_000, "max_wall_s": 900.0, "eval_every": 2500,
              "eval_episodes": 4, "eval_scenario": "circle-8,random-20,random-32", "checkpoint_every": 5000},
             {"action_l2": 0.05}),
}
"""{variant: (TrainConfig fields, DDPGConfig fields)} that differ from TrainConfig(): 'memory'
is actor.npz / ddpg.pt (the shipped `hnrn`), 'hnrn' actor_paper.npz / ddpg_paper.pt
(`hnrn-paper`, `ddpg`; trained with `--eval-additions`, a CLI option outside TrainConfig),
'plus' actor_plus.npz / ddpg_plus.pt (`hnrn-plus`). The 'memory' recipe's choices are argued in
docs/design.md and docs/results.md."""

DEFAULT_VARIANT = "memory"


def recipe(variant: str = DEFAULT_VARIANT) -> TrainConfig:
    """TrainConfig() with the fields of `variant`'s recipe (in-process and `--distributed` alike:
    a fleet's worlds cycle through the same mix, deploy/train_distributed.py `world_layouts`)."""
    outer, ddpg = RECIPES[variant]
    base = TrainConfig()
    return replace(base, **outer, ddpg=replace(base.ddpg, **ddpg))
