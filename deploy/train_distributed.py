"""The fleet behind `hnrn train ddpg --distributed`: world services and one agent process per
robot, started as `hnrn launch --learn` starts them (deploy/launch.py, deploy/supervisor.py),
with the trainer process as their learner (services/fleet_sampler.py).

The trainer runs the recipe of `hnrn train ddpg` (its prior in-process, then DDPG); only its
rows come from here. Each world cycles through its share of the training mix (`world_layouts`:
a smaller layout's spare robots sit out, hnrn_core/scenarios/cycle.py) with the scenario seeds
the in-process sampler would give its world j (`transitions.episode_seed`), each episode
`max(world_steps, episode_steps)` steps long. The agents run the training policy
(`memory_student` for variant memory: the deployed `hnrn` without its stall recovery; the paper's
hierarchy for variant hnrn) around the trainer's actor at the fleet's start, with the run's
exploration noise (decaying with the update count of every actor they swap in), and send each
transition with the run's reward (`--reward`, a `RewardSpec`). The worlds are paced by the
trainer (services/pacing.py): each runs at most `max_lead_steps` steps ahead of the last of its
steps the trainer took, so the fleet's CPU never starves the learner.
"""

from __future__ import annotations

import json
import shutil
import threading
from pathlib import Path

import numpy as np

from hnrn_core.errors import UserError
from services.pacing import DEFAULT_LEAD_STEPS, MIN_LEAD_STEPS


def initial_weights(run_dir: Path, seed: int, variant: str = "memory") -> Path:
    """DDPG's initial actor of `variant` for `seed`, next to the shipped HMM (what `hnrn launch
    --learn` starts agents and learner from when no trained actor exists)."""
    from hnrn_core.policies.hnrn import WEIGHTS_DIR
    from hnrn_core.training.ddpg_loop import TrainConfig, actor_dim
    from hnrn_core.training.ddpg import DDPG

    if not (WEIGHTS_DIR / "hmm.npz").exists():
        raise UserError(f"{WEIGHTS_DIR}/hmm.npz missing: run `hnrn train hmm --out {WEIGHTS_DIR}` first")
    init = Path(run_dir) / "init"
    init.mkdir(parents=True, exist_ok=True)
    np.savez(init / "actor.npz", **DDPG(actor_dim(variant), 2, TrainConfig().ddpg, seed=seed).actor_params())
    shutil.copy(WEIGHTS_DIR / "hmm.npz", init / "hmm.npz")
    return init


def check_distributed(cfg) -> None:
    """What the fleet cannot do of a TrainConfig, said before anything starts (its scenario mix
    needs no check here: every training layout is a registry scenario, which world services build)."""
    if cfg.variant == "plus":
        raise UserError("--distributed trains variants memory and hnrn (the agents send no hnrn-plus residual input)")
    if cfg.variant == "hnrn" and cfg.critic_sees_target:
        raise UserError("--distributed --variant hnrn needs --scan-only-critic (the agents send the actor's input only)")
    if cfg.behaviour != "hnrn" or cfg.movers:
        raise UserError("--distributed runs the fused policy on every robot: no --behaviour actor, no --movers")


def world_layouts(cfg, worlds: int) -> list[str]:
    """The layout cycle each fleet world runs (hnrn_core/scenarios/cycle.py), every layout of the
    mix in one of them: the mix, largest layouts first, cut into `worlds` runs of similar robot
    totals (the fewest agent processes among equal cuts). A world has as many agents as its
    largest layout, so grouping large with large keeps the fleet small: 2 worlds of the shipped
    mix are random-32,random-24,random-20 (32 agents) and the rings, dense and parked layouts (16).
    With more worlds than layouts, world j runs the j-th layout alone, in turn."""
    from itertools import combinations

    from hnrn_core.scenarios import parse_name

    mix = sorted(cfg.scenario_mix, key=lambda name: -parse_name(name)[1])
    size = [parse_name(name)[1] for name in mix]
    w = int(worlds)
    if w >= len(mix):
        return [mix[j % len(mix)] for j in range(w)]
    best = None
    for cuts in combinations(range(1, len(mix)), w - 1):
        bounds = (0, *cuts, len(mix))
        groups = [range(a, b) for a, b in zip(bounds, bounds[1:])]
        key = (max(sum(size[i] for i in g) for g in groups), sum(size[g[0]] for g in groups))
        if best is None or key < best[0]:
            best = (key, groups)
    return [",".join(mix[i] for i in g) for g in best[1]]


class Fleet:
    """Starts the fleet in a thread of this process (the launcher supervises it there) and stops it."""

    def __init__(self, cfg, run_dir: Path, hmm_path: Path, worlds: int, mode: str = "lockstep",
                 lockstep_timeout_s: float = 30.0, progress: bool = False, max_lead_steps: int = DEFAULT_LEAD_STEPS):
        """`max_lead_steps`: how far a world may run ahead of the trainer (0: not paced, the
        fleet runs free and the sampler's catch-up feeds the trainer what piled up)."""
        self.cfg, self.run_dir, self.hmm_path = cfg, Path(run_dir), Path(hmm_path)
        self.n_worlds, self.mode, self.lockstep_timeout_s = int(worlds), mode, float(lockstep_timeout_s)
        if max_lead_steps and (mode != "lockstep" or max_lead_steps < MIN_LEAD_STEPS):
            raise UserError(f"--max-lead-steps paces lockstep worlds, at least {MIN_LEAD_STEPS} steps ahead "
                            f"(0: unpaced), got {max_lead_steps}")
        self.max_lead_steps = int(max_lead_steps)
        self.progress = progress
        self.stop_event = threading.Event()
        self.thread: threading.Thread | None = None
        self.result = None
        self.error: BaseException | None = None
        self.names = [f"w{j}" for j in range(self.n_worlds)]

    def launch_config(self, weights: Path, port: int, noise: float, skip: int = 0):
        from deploy.launch import LaunchConfig
        from hnrn_core.training.samplers import reward_spec
        from hnrn_core.training.transitions import train_seed_base

        cfg = self.cfg
        scenarios = world_layouts(cfg, self.n_worlds)
        options = {"weights_dir": str(weights), "lambda_mode": cfg.lambda_mode, "exploration_noise": float(noise),
                   "noise_correlation": float(cfg.noise_correlation)}
        policy = "hnrn" if cfg.variant == "memory" else "hnrn-paper"
        if cfg.variant == "memory":
            options["recovery"] = False  # memory_student: the deployed hnrn without its stall recovery
        agent_args = ["--experience-batch", "1", "--reward", json.dumps(reward_spec(cfg).as_dict()),
                      "--noise-schedule", f"{cfg.noise},{cfg.noise_final},{cfg.updates}"]
        return LaunchConfig(
            scenario=scenarios[0], world_scenarios=scenarios, worlds=self.n_worlds, mode=self.mode, learn=True,
            external_learner=True, port=port, seed=train_seed_base(cfg.seed) + int(skip), episodes=0,
            max_steps=max(cfg.world_steps, cfg.episode_steps), policy=policy, policy_options=options,
            log_dir=str(self.run_dir / "fleet" / "logs"), progress=self.progress, agent_args=agent_args,
            extra_world_args=["--lockstep-timeout", str(self.lockstep_timeout_s),
                              *(["--pace-by-learner", "--max-lead-steps", str(self.max_lead_steps)]
                                if self.max_lead_steps else [])])

    def start(self, params: dict, noise: float, skip: int = 0) -> str:
        """Write the agents' first actor, start the fleet (its worlds' first `skip` layouts
        skipped: a resumed run's were learned from); the router's endpoint."""
        from hnrn_core.policies.numpy_actor import NumpyActor
        from services.transport import free_port, wait_for_port

        weights = self.run_dir / "fleet" / "weights"
        weights.mkdir(parents=True, exist_ok=True)
        NumpyActor.from_params(params).save_npz(weights / ("actor.npz" if self.cfg.variant == "memory" else "actor_paper.npz"))
        shutil.copy(self.hmm_path, weights / "hmm.npz")
        port = free_port()
        lc = self.launch_config(weights, port, noise, skip)

        def body():
            from deploy.launch import launch

            try:
                self.result = launch(lc, stop=self.stop_event)
            except BaseException as exc:  # reported by alive() / the trainer
                self.error = exc

        self.thread = threading.Thread(target=body, name="fleet", daemon=False)
        self.thread.start()
        if not wait_for_port("127.0.0.1", port, 30.0):
            self.stop()
            raise UserError(f"the fleet's router did not come up: see {lc.log_dir}")
        return f"tcp/127.0.0.1:{port}"

    def summary(self) -> dict:
        """What the fleet's robots did while it trained (the worlds' episodes, noise and all):
        per world, episodes, mean collision rate, robot success and episode success."""
        out, pacing = {}, {}
        for w in (self.result.worlds if self.result is not None else []):
            if "pacing" in w:
                pacing[w["world"]] = w["pacing"]
            m = [e["metrics"] for e in w.get("episodes", [])]
            if m:
                out[w["world"]] = {"scenario": w.get("scenario"), "episodes": len(m),
                                   "collision_rate": float(np.mean([x["collision_rate"] for x in m])),
                                   "robot_success_rate": float(np.mean([x["robot_success_rate"] for x in m])),
                                   "success_rate": float(np.mean([bool(x["success"]) for x in m]))}
        deaths = self.result.deaths if self.result is not None else []
        shares = [p["paced_share"] for p in pacing.values() if p.get("paced_share") is not None]
        return {"max_lead_steps": self.max_lead_steps or None,
                "paced_share": round(float(np.mean(shares)), 4) if shares else None,
                "pacing": pacing, "while_training": out, "process_deaths": len(deaths),
                "logs": str(self.run_dir / "fleet" / "logs")}

    def alive(self) -> bool:
        return self.thread is not None and self.thread.is_alive()

    def stop(self) -> None:
        self.stop_event.set()
        if self.thread is not None:
            self.thread.join(120.0)


def fleet_sampler(cfg, run_dir: Path, hmm_path: Path, worlds: int, progress: bool = False,
                  max_lead_steps: int = DEFAULT_LEAD_STEPS, learner_worlds: int = 0):
    """The `sampler` argument of `Trainer` for a fleet of `worlds` world services, paced by the
    trainer at `max_lead_steps` (0: unpaced), with `learner_worlds` on-policy worlds of the
    learner's own (hnrn_core/training/samplers.py `WithLearnerWorlds`)."""
    from hnrn_core.training.samplers import WithLearnerWorlds
    from services.fleet_sampler import FleetSampler

    check_distributed(cfg)
    fleet = Fleet(cfg, run_dir, hmm_path, worlds, progress=progress, max_lead_steps=max_lead_steps)

    def make(trainer):
        def start(params):
            return fleet.start(params, trainer.noise_std(), max(s.world_episodes, default=0))

        s = FleetSampler(trainer, fleet.names, start, fleet.alive, fleet.stop, extra_stats=fleet.summary)
        s.fleet = fleet
        return WithLearnerWorlds(trainer, s, learner_worlds) if learner_worlds else s

    return make
