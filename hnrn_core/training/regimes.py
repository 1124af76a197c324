"""The two comparison regimes of Fig 4 ((a) hybrid, (b) two-stage), next to HNRN's collision-only one:

- `hybrid`: end-to-end DDPG. The actor sees scan + target + own velocity (65 inputs,
  `policies/two_stage.py`) and alone drives the robot; reward = the hybrid reward (arrival +15,
  progress 2.5/m, collision -15, rotation penalty); trained directly in the multi-robot worlds.
- `two-stage`: the same actor and reward, first trained obstacle-free with a target (single-robot
  worlds, target 0.5-4 m away) for `stage1_fraction` of the update budget, then in the same
  multi-robot worlds as `hybrid`.

Everything else is the collision-only trainer's (`ddpg_loop.Trainer`, subclassed here): the
same DDPG (Table 1), scenario mix, 30-step cap, exploration-noise schedule, update cadence,
CSV rows, periodic random-20 evaluation (the actor alone here, the fused HNRN policy there) and
checkpoints, so that the three regimes differ only in what the actor sees and is rewarded for.
Arrival and collision are terminal here (the hybrid reward pays arrival once); the cap truncates.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from hnrn_core.errors import UserError
from hnrn_core.policies.base import to_cmd_vel
from hnrn_core.policies.numpy_actor import NumpyActor
from hnrn_core.policies.two_stage import INPUT_DIM, TargetAwarePolicy, target_aware_input
from hnrn_core.rollout import observe
from hnrn_core.scenarios.base import DEFAULT_RADIUS_M, Scenario
from hnrn_core.training.transitions import Transition, noise_at
from hnrn_core.training.ddpg_loop import Trainer, TrainConfig
from hnrn_core.training.periodic_eval import evaluation_summary
from hnrn_core.training.training_scenarios import training_scenario
from hnrn_core.training.ddpg import DDPG
from hnrn_core.training.hybrid_reward import HybridReward, goal_distance
from hnrn_core.world import World

REGIMES = ("hybrid", "two-stage")
WEIGHTS_FILES = {"hybrid": "ddpg_hybrid.npz", "two-stage": "two_stage.npz"}
STAGE1_FRACTION = 1.0 / 3.0
"""Share of the update budget spent in the obstacle-free first stage (ours; the paper gives none)."""
STAGE1_WORLDS = 16
"""Single-robot worlds stepped side by side in stage 1 (16 rows per step)."""


def single_target_scenario(seed: int) -> Scenario:
    """Stage 1 of two-stage: one robot, no obstacles besides the arena walls, target 0.5-4 m away."""
    rng = np.random.default_rng(seed)
    start = rng.uniform(-5.0, 5.0, 2)
    ang, dist = rng.uniform(-np.pi, np.pi), rng.uniform(0.5, 4.0)
    goal = np.clip(start + dist * np.array([np.cos(ang), np.sin(ang)]), -5.5, 5.5)
    return Scenario(name="single-target", seed=seed, starts=start[None], yaws=rng.uniform(-np.pi, np.pi, 1),
                    goals=goal[None], radii=np.full(1, DEFAULT_RADIUS_M))


class RegimeTrainer(Trainer):
    """ddpg_loop.Trainer with the target-aware actor, the hybrid reward and (two-stage) a
    first stage in single-robot worlds."""

    def __init__(self, cfg: TrainConfig, regime: str, run_dir, log=None, eval_fn=None,
                 stage1_updates: int = 0, stage1_worlds: int = STAGE1_WORLDS, reward: HybridReward | None = None):
        if regime not in REGIMES:
            raise UserError(f"unknown regime {regime!r}: use one of {', '.join(REGIMES)}")
        self.regime = regime
        self.reward_fn = reward or HybridReward()
        self.stage1_updates = int(stage1_updates)
        self._stage1: list[dict] = []
        super().__init__(cfg, None, run_dir, log, eval_fn)
        # The parent built a scan-only agent and slots for it: rebuild both for the 65-D actor.
        self.agent = DDPG(INPUT_DIM, 2, cfg.ddpg, cfg.seed)
        self.critic_extra = 0  # the target-aware actor already sees what the critic would add
        self.rng = np.random.default_rng(cfg.seed + 7)
        self.episodes = 0
        self._slots = [self._new_slot(k) for k in range(cfg.worlds)]
        self._stage1 = [self._new_stage1_slot() for _ in range(stage1_worlds if self.stage1_updates > 0 else 0)]

    @property
    def in_stage1(self) -> bool:
        return self.agent.updates < self.stage1_updates

    def _policy(self, seed: int):
        return TargetAwarePolicy(NumpyActor.from_params(self.agent.actor_params()), self.cfg.noise, seed, self.regime)

    def _slot(self, scenario: Scenario, seed: int) -> dict:
        world = World(scenario)
        policy = self._policy(seed)
        policy.reset(world.n_robots, seed)
        self.episodes += 1
        return {"world": world, "policy": policy, "t": 0, "obs": observe(world), "dist": goal_distance(world.state)}

    def _new_slot(self, k: int) -> dict:
        seed = int(self.rng.integers(0, 2**31))
        name = self.cfg.scenario_mix[int(self.rng.integers(len(self.cfg.scenario_mix)))]
        return self._slot(training_scenario(name, seed), seed)

    def _new_stage1_slot(self) -> dict:
        seed = int(self.rng.integers(0, 2**31))
        return self._slot(single_target_scenario(seed), seed)

    def step_worlds(self) -> float:
        stage1 = self.in_stage1 and bool(self._stage1)
        slots = self._stage1 if stage1 else self._slots
        rewards = []
        sync = self.steps % self.cfg.sync_every == 0
        params = self.agent.actor_params() if sync else None
        for k, slot in enumerate(slots):
            world, policy, obs = slot["world"], slot["policy"], slot["obs"]
            if sync:
                policy.set_actor_params(params, self.agent.updates)
            policy.exploration_noise = noise_at(self.cfg.noise, self.cfg.noise_final, self.agent.updates, self.cfg.updates)
            action = policy.act(obs)
            x, a_taken = policy.last_actor_input, policy.last_collision_action
            cmd = to_cmd_vel(action, world.config)
            active = obs.active
            cmd[~active] = 0.0
            ev = world.step(cmd)
            slot["t"] += 1
            nobs = observe(world)
            hit = np.zeros(world.n_robots, bool)
            hit[ev.collided] = True
            arrived = np.zeros(world.n_robots, bool)
            arrived[ev.arrived] = True
            dist = goal_distance(world.state)
            r = self.reward_fn(slot["dist"], dist, arrived, hit, cmd[:, 1])
            slot["dist"] = dist
            cap = slot["t"] >= self.cfg.episode_steps
            terminated = hit | arrived
            truncated = cap & ~terminated
            a = active
            self.agent.add(Transition(x[a], a_taken[a], r[a], target_aware_input(nobs)[a], terminated[a], truncated[a]))
            rewards.append(r[a])
            if cap or world.all_done:
                slots[k] = self._new_stage1_slot() if stage1 else self._new_slot(k)
            else:
                slot["obs"] = nobs
        self.steps += 1
        return float(np.concatenate(rewards).mean()) if rewards else float("nan")


def make_actor_eval_fn(scenario: str, episodes: int, seed: int = 10_000):
    """The target-aware actor alone, on the same seeds as the collision-only trainer's HNRN eval."""

    def fn(actor: NumpyActor) -> dict:
        return evaluation_summary(TargetAwarePolicy(actor), scenario, episodes, seed)

    return fn


REGIME_UNUSED = ("world_steps", "variant", "lambda_mode", "reward_range_m", "collision_penalty", "collision_terminal",
                 "critic_sees_target", "movers", "prior", "prior_episodes", "prior_updates", "prior_rounds",
                 "noise_correlation", "anchor_weight", "stale_anchor_weight", "stale_after")
"""TrainConfig (and DDPGConfig) fields the regimes do not read: they have their own actor,
reward, roll-outs and noise, and no prior to anchor to."""


def train_regime(args, cfg: TrainConfig) -> int:
    """`hnrn train ddpg --regime hybrid|two-stage` (and `hnrn train two-stage`): cfg is what the
    options of tools/train_ddpg.py describe, args those options (with optional stage1_fraction /
    stage1_worlds). The roll-outs are always the actor's alone."""
    import time

    import torch
    from tqdm import tqdm

    from hnrn_core.training.logs import CsvLog, plot_curves, record_manifest

    regime = args.regime
    if regime not in REGIMES:
        raise UserError(f"unknown regime {regime!r}: use one of {', '.join(REGIMES)}")
    cfg = replace(cfg, behaviour="actor")
    torch.set_num_threads(args.threads)
    fraction = float(getattr(args, "stage1_fraction", STAGE1_FRACTION)) if regime == "two-stage" else 0.0
    if not 0.0 <= fraction < 1.0:
        raise UserError(f"--stage1-fraction must be in [0, 1), got {fraction}")
    stage1_updates = int(round(fraction * cfg.updates))
    run_dir = Path(args.run_dir if args.run_dir != "runs/ddpg" else f"runs/ddpg-{regime}")
    run_dir.mkdir(parents=True, exist_ok=True)
    # the run folder unless `--out` names another (the shipped weights change only when named)
    out = None if (args.out or "").lower() == "none" else (Path(args.out) if args.out else run_dir / "weights")
    eval_fn = make_actor_eval_fn(cfg.eval_scenario, cfg.eval_episodes) if args.eval_every else None
    log = CsvLog(run_dir / "train.csv", resume=args.resume)
    trainer = RegimeTrainer(cfg, regime, run_dir, log, eval_fn, stage1_updates=stage1_updates,
                            stage1_worlds=int(getattr(args, "stage1_worlds", STAGE1_WORLDS)))
    (run_dir / "regime.json").write_text(json.dumps({"regime": regime, "stage1_updates": stage1_updates,
                                                     "updates": cfg.updates, "seed": cfg.seed}) + "\n")
    if args.resume:
        if not trainer.resume():
            raise UserError(f"--resume: no checkpoint in {run_dir}: start without --resume")
        print(f"resumed from {run_dir / 'checkpoint.pt'} at update {trainer.agent.updates}")
    t0 = time.time()
    with tqdm(total=cfg.updates, initial=trainer.agent.updates, desc=f"ddpg {regime}", unit="upd", mininterval=5.0) as bar:
        result = trainer.run(bar)
    plot_curves(run_dir / "train.csv", run_dir / "train.png", f"DDPG {regime} regime (seed {cfg.seed})")
    print(json.dumps({k: (list(v) if isinstance(v, tuple) else v) for k, v in result.items()}
                     | {"regime": regime, "stage1_updates": stage1_updates, "run_dir": str(run_dir), "session_wall_s": time.time() - t0}))
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        src = run_dir / ("actor_best.npz" if args.select in ("best", "compare") and (run_dir / "actor_best.npz").exists() else "actor_final.npz")
        name = WEIGHTS_FILES[regime]
        NumpyActor.from_npz(src).save_npz(out / name)
        command, resumed_by = trainer.provenance()
        record_manifest(out, [name], cfg.seed, result["wall_s"],
                        {"method": "two-stage" if regime == "two-stage" else "ddpg-hybrid", "regime": regime,
                         "updates": result["updates"], "stage1_updates": stage1_updates,
                         "transitions": result["transitions"], "selected": src.name, "best_eval": list(result["best"]),
                         **resumed_by}, command=command)
        print(f"wrote {out / name} (from {src.name})")
    return 0
