"""`hnrn train --distributed`: DDPG through the learner service, one agent process per robot.

The run: an initial actor (DDPG's own initialisation for `--seed`) is written next to the shipped
HMM; `hnrn launch --learn` starts `--worlds` world services (training episodes of `--max-steps`,
default the 30 steps of Table 1, each episode a new seed), their agents running HNRN with
exploration noise on the collision action and publishing experience, and one learner that
trains on all of it and publishes versioned weights the agents swap in. At the end the learned
actor is exported (`actor.npz`) and the HNRN policy is evaluated in-process with the initial and
the learned actor on the same seeds, so the report says whether the success rate rose.
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path

import numpy as np

from hnrn_core.errors import UserError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("distributed training (with --distributed)")
    g.add_argument("--seed", type=int, default=0, help="derives the initial actor, the worlds' episodes and the noise")
    g.add_argument("--scenario", default="random-8", help="training scenario (a new seed each episode)")
    g.add_argument("--worlds", type=int, default=1, help="world services feeding the one learner")
    g.add_argument("--duration", type=float, default=120.0, help="seconds of training")
    g.add_argument("--max-steps", type=int, default=30, help="training episode cap (Table 1: 30)")
    g.add_argument("--exploration-noise", type=float, default=0.3)
    g.add_argument("--updates-per-transition", type=float, default=0.25)
    g.add_argument("--run-dir", default="runs/train-distributed")
    g.add_argument("--eval-scenario", default=None, help="in-process evaluation before/after (default the training scenario)")
    g.add_argument("--eval-episodes", type=int, default=5)
    g.add_argument("--json", action="store_true")


def evaluate(weights_dir: Path, scenario: str, episodes: int, seed: int) -> dict:
    """HNRN with these weights, in-process, on seeds no training episode used (seed + 50000 + k)."""
    from hnrn_core.metrics import aggregate
    from hnrn_core.policies.registry import make_policy
    from hnrn_core.rollout import run_scenario

    eps = [run_scenario(scenario, make_policy("hnrn", weights_dir=str(weights_dir)), seed=seed + 50_000 + k).metrics
           for k in range(episodes)]
    agg = aggregate(eps)
    return {k: agg[k] for k in ("success_rate", "robot_success_rate", "collision_rate", "timeout_rate")}


def initial_weights(run_dir: Path, seed: int) -> Path:
    """DDPG's initial actor for `seed` next to the shipped HMM: what agents and learner start from."""
    from hnrn_core.policies.hnrn import WEIGHTS_DIR
    from hnrn_core.policies.numpy_actor import ACTOR_BEAMS
    from hnrn_core.training.collision_only import TrainConfig
    from hnrn_core.training.ddpg import DDPG

    if not (WEIGHTS_DIR / "hmm.npz").exists():
        raise UserError(f"{WEIGHTS_DIR}/hmm.npz missing: run `hnrn train hmm --out {WEIGHTS_DIR}` first")
    init = Path(run_dir) / "init"
    init.mkdir(parents=True, exist_ok=True)
    np.savez(init / "actor.npz", **DDPG(ACTOR_BEAMS, 2, TrainConfig().ddpg, seed=seed).actor_params())
    shutil.copy(WEIGHTS_DIR / "hmm.npz", init / "hmm.npz")
    return init


def learning_run(scenario: str, worlds: int, duration_s: float, run_dir: Path, seed: int = 0, max_steps: int = 30,
                 exploration_noise: float = 0.3, updates_per_transition: float = 0.25, progress: bool = True):
    """`hnrn launch --learn` with `worlds` worlds feeding one learner, from `initial_weights`."""
    from deploy.launch import LaunchConfig, launch

    run_dir = Path(run_dir)
    init = initial_weights(run_dir, seed)
    return launch(LaunchConfig(
        scenario=scenario, learn=True, seed=seed, episodes=0, duration_s=duration_s, max_steps=max_steps,
        policy="hnrn", policy_options={"weights_dir": str(init), "exploration_noise": exploration_noise},
        worlds=worlds, log_dir=str(run_dir / "logs"), progress=progress,
        learner_args=["--checkpoint-dir", str(run_dir / "checkpoint"), "--init-actor", str(init / "actor.npz"),
                      "--seed", str(seed), "--log", str(run_dir / "learner.csv"),
                      "--updates-per-batch", str(updates_per_transition)]))


def run(args) -> int:
    from hnrn_core.policies.hnrn import WEIGHTS_DIR
    from hnrn_core.training.ddpg import DDPG

    from deploy.launch import summary_lines

    seed = int(args.seed)
    if args.duration <= 0 or args.worlds < 1:
        raise UserError("--duration must be > 0 and --worlds >= 1")
    run_dir = Path(args.run_dir)
    init = run_dir / "init"
    ckpt = run_dir / "checkpoint"
    t0 = time.monotonic()
    res = learning_run(args.scenario, args.worlds, args.duration, run_dir, seed, args.max_steps,
                       args.exploration_noise, args.updates_per_transition)
    if res.returncode != 0:
        for line in summary_lines(res):
            print(line)
        return res.returncode
    learned = run_dir / "learned"
    learned.mkdir(exist_ok=True)
    np.savez(learned / "actor.npz", **DDPG.from_checkpoint(ckpt / "learner.pt").actor_params())
    shutil.copy(WEIGHTS_DIR / "hmm.npz", learned / "hmm.npz")
    eval_scenario = args.eval_scenario or args.scenario
    report = {
        "command": "hnrn train --distributed", "seed": seed, "scenario": args.scenario, "worlds": args.worlds,
        "duration_s": args.duration, "wall_s": round(time.monotonic() - t0, 1),
        "learner": res.learner, "experience_per_s": res.experience_per_s,
        "episodes": sum(len(w["episodes"]) for w in res.worlds),
        "eval_scenario": eval_scenario, "eval_episodes": args.eval_episodes,
        "eval_initial_actor": evaluate(init, eval_scenario, args.eval_episodes, seed),
        "eval_learned_actor": evaluate(learned, eval_scenario, args.eval_episodes, seed),
        "actor": str(learned / "actor.npz"), "log": str(run_dir / "learner.csv"),
    }
    (run_dir / "report.json").write_text(json.dumps(report, indent=1, default=str))
    if args.json:
        print(json.dumps(report, default=str))
    else:
        for k, v in report.items():
            print(f"{k}: {v}")
    return 0
