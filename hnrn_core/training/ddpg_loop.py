"""The DDPG training loop of HNRN's collision-avoidance actor, one loop for its three variants
(`TrainConfig.variant`): the paper's scan-only actor with the collision-only reward
(rewards.py), the hnrn-plus residual actor with the hybrid reward, and the shipped memory actor
inside the deployed fused loop (memory.py). The Fig 4 regimes subclass it (regimes.py); the
training layouts are in training_scenarios.py, the periodic evaluation in periodic_eval.py.

`Trainer` is the recipe; where its rows come from is a sampler (samplers.py): several worlds
stepped at once in this process through `World.step` (the one way to step), or a fleet of agent
processes over Zenoh (services/fleet_sampler.py). Every
robot runs the HNRN policy with exploration noise on its collision action, all robots share one
actor, and each step adds one transition per active robot: (actor input, collision action,
eq-5 coverage + collision penalty, next actor input, terminated, truncated). Collision =
terminated (no bootstrap); the 30-step cap (Table 1) and arrival = truncated (bootstrap: the
collision-only reward has no target term, so arriving does not end the value of a state).

Design choices (ours, within what the paper leaves open):
- Behaviour is the fused HNRN policy (target + noisy actor weighted by the HMM's lambda_s), so the
  actor learns in the situations it meets when deployed: robots driving to targets through each
  other. `behaviour="actor"` trains on the actor alone instead (pure avoidance roll-outs).
- Scenario mix: besides the registry's random-N, dense layouts (hnrn_core/scenarios/training.py): robots on a small
  circle (1.2-3 m) crossing to the opposite point, and random layouts packed in a smaller square,
  so that 30-step episodes are full of encounters (a 5 m circle needs ~50 steps to first meet).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from hnrn_core.policies.actor_memory import MEMORY_DIM
from hnrn_core.policies.hazard import HazardModel
from hnrn_core.policies.hnrn import PLUS_EXTRA, command_and_velocity
from hnrn_core.policies.numpy_actor import ACTOR_BEAMS, NumpyActor
from hnrn_core.policies.target import target_velocity
from hnrn_core.training.ddpg import DDPG, DDPGConfig
from hnrn_core.training.logs import command_line
from hnrn_core.training.memory import VARIANTS, distill_orca
from hnrn_core.training.periodic_eval import evaluation_key
from hnrn_core.training.rewards import COLLISION_PENALTY, REWARD_RANGE_M
from hnrn_core.training.samplers import InProcessSampler, SamplerEnded
from hnrn_core.training.transitions import noise_at


@dataclass
class TrainConfig:
    seed: int = 0
    """Seed of everything."""
    updates: int = 60_000
    """Stop after this many gradient steps."""
    max_wall_s: float = 1800.0
    """Wall-time budget in s (the 30-minute budget): training stops at `updates` or at this, whichever comes first."""
    worlds: int = 4
    """Worlds stepped side by side (a fleet: world services, each cycling through its share of
    the mix, deploy/train_distributed.py `world_layouts`)."""
    episode_steps: int = 30
    """Training episode cap (Table 1): a robot's episode is truncated (bootstrapped) every 30 steps."""
    world_steps: int = 30
    """How long a world lives before a new layout replaces it (a multiple of episode_steps).
    Design choice: 30 = every episode starts from a fresh layout; longer lets the 30-step
    episodes start mid-run, among robots already parked on their targets (which the evaluation
    is full of and fresh layouts never show)."""
    scenario_mix: tuple[str, ...] = ("random-24", "random-32", "dense-16", "ring-12", "ring-8", "obstacles-16")
    """The training layouts, one drawn for each new world: registry names, plus `ring-N` (N robots on a 1.2-3 m circle), `crossing-N` (on a 2-5 m circle
    anywhere in the arena) and `dense-N` (random in a 6-8 m square); all cross to the opposite or a
    random point."""
    behaviour: str = "hnrn"
    """Roll-outs with the fused HNRN policy ('hnrn', as deployed) or the actor alone ('actor')."""
    variant: str = "hnrn"
    """'hnrn': the paper's scan-only actor, collision-only reward. 'plus': the hnrn-plus actor
    (scan + target command in, hybrid reward: progress, arrival and collision). 'memory': the
    shipped `hnrn` actor (hnrn_core/policies/actor_memory.py: three scans, the target command, the
    velocity and lambda_s in), trained inside the deployed fused loop (clear approach, speed
    guard, lambda_s cap; no stall recovery, so that the actor learns to resolve encounters
    itself) with the progress + arrival + collision reward (memory_reward says why)."""
    lambda_mode: str = "rank"
    """How the behaviour policy maps the HMM's filtered state to lambda_s: 'rank' (of the most
    probable state, the paper's) or 'expected' (rank under the posterior)."""
    reward_range_m: float | None = REWARD_RANGE_M
    """Eq-5 coverage of the reward on the scan clipped at this range (None = the full 3.5 m).
    Design choice (ours): the same near-field view as the hazard evaluator. On the full range the
    arena walls, in view almost everywhere, make much of the coverage: a robot alone 2 m from a
    wall scores -0.10 per step, a robot 0.6 m in front of a neighbour in mid-arena -0.11, so
    the reward hardly tells a robot stuck in front of a neighbour from one driving past a wall.
    Clipped at 1.0 m the first costs 0 and the second -0.07 per step."""
    collision_penalty: float = COLLISION_PENALTY
    """Reward of the step on which a robot touches anything, < 0 (its episode ends there)."""
    collision_terminal: bool = True
    """True: a collision is terminal (no bootstrap: nothing after it counts). False: it ends the
    robot's episode but its value goes on (bootstrapped like the cap). Why the option: every
    coverage reward is <= 0, so with a terminal collision a robot stuck in clutter can stop the
    negative stream by crashing, which is why the penalty must be as large as -100; bootstrapped,
    a crash never ends what the state it leaves (touching something) goes on costing, and a
    milder penalty (e.g. -10) can no longer teach crashing."""
    critic_sees_target: bool = True
    """Asymmetric actor-critic (variant hnrn): the critic also sees the target controller's command
    and the robot's own velocity; the actor still sees the scan only (the paper's actor input). Design choice
    (ours): the fused command is v_target + lambda2 lambda_s a, so what an avoidance action leads to
    depends on where the target pulls, which a scan-only critic cannot see: to it turning aside
    and braking look alike, and braking is the safe bet. Knowing the pull, it can tell that
    turning lets the target carry the robot past. Only training uses it; deployment is unchanged."""
    movers: float = 0.0
    """Fraction of each training world's robots driven by the target controller alone ("movers":
    they drive straight at their targets and never yield; their rows are not learned from).
    Design choice (ours): among robots that all share the avoidance actor, backing off in front of
    an obstacle never gets punished, so the fused policy learns to brake where the target pulls and
    robots stall face to face. A mover keeps coming, so the actor only avoids it by getting out
    of its way: turning and driving on, which is what lets the fused robots pass each other."""
    prior: str = ""
    """'' = a random initial actor (plain DDPG); 'orca' = DAgger of orca-tuned's crossings into the
    memory actor's part of eq 9 (hnrn_core/training/distill.py); a scripted avoidance's name
    (e.g. 'turn-and-drive') = the actor first imitates it (hnrn_core.training.prior says why)."""
    prior_episodes: int = 90
    """Roll-outs the imitation learns from (prior 'orca': per DAgger round)."""
    prior_updates: int = 8_000
    """Regression steps of the imitation (batch 512); prior 'orca': after each DAgger round."""
    prior_rounds: int = 5
    """Prior 'orca': DAgger rounds (the first driven by ORCA alone)."""
    critic_warmup: int = 0
    """The first this many DDPG updates train the critic only. Why: a fresh critic's gradient is
    noise, and following it would erase an imitated actor before the critic knows what it does."""
    stale_anchor_weight: float = 5.0
    """The anchor's weight while the actor the robots run is more than `stale_after` updates behind the
    trainer's (the larger of this and `ddpg.anchor_weight`; no anchor stays none). Why: DDPG's actor
    climbs the critic's Q(s, mu(s)), and the critic knows only the actions in the buffer. In-process
    the robots run the trainer's actor (pushed every `sync_every` steps), so the buffer holds
    actions near mu. A fleet's agents run a checked actor that changes only when the trainer's beats
    it (services/fleet_sampler.py): the buffer then holds an older actor's actions, and the further
    mu moves from them the more the critic's answer is extrapolation. Holding mu nearer the prior
    (TD3+BC's remedy for experience from another policy) keeps it where the critic knows.
    The weight a stale buffer needs follows from how far the robots' actions lag, not from the
    anchor that suits fresh experience, so it is a weight of its own rather than a multiple.
    Measured (docs/benchmarks.md, Learning): a fleet at weight 1.0 throughout, or at 1.5 while
    stale, lost every check and its actor collapsed; at 5 while stale, training seed 0 reached the
    in-process actor's success (5 of 11 checks passed with the anchor at 1.0, 8 of 13 at 0.3),
    seeds 1 and 2 fell 0.04-0.06 short at random-32 (seed 1's weaker prior passed no check at 1.0,
    2 of 10 at 0.3); in-process, 5.0 throughout gave a slower actor than 1.0, and 0.3 the shipped
    one."""
    stale_after: int = 1_000
    """Updates the robots' actor may lag the trainer's before `stale_anchor_weight` applies. In-process
    the lag is at most `sync_every * updates_per_step` (20 in the shipped recipe): never stale."""
    noise: float = 0.3
    """Initial std of the Gaussian exploration noise on the collision action."""
    noise_final: float = 0.1
    """Noise decays linearly to this over the run."""
    noise_correlation: float = 0.0
    """AR(1) correlation of the exploration noise from one 0.1 s step to the next (0 = white
    noise; 0.9 = about a second, like the DDPG paper's Ornstein-Uhlenbeck noise)."""
    learning_starts: int = 5_000
    """Transitions gathered before the first update."""
    updates_per_step: int = 1
    """Gradient steps per step of all worlds."""
    sync_every: int = 10
    """Steps between actor weight pushes to the in-process behaviour policies. A fleet's agents
    (services/fleet_sampler.py) get the trainer's actor only when, after a periodic evaluation,
    it beats theirs on an evaluation of both on the same fresh seeds."""
    log_every: int = 500
    """Updates between CSV rows."""
    eval_every: int = 5_000
    """Updates between evaluations of the full HNRN policy (0 = none)."""
    eval_scenario: str = "random-20"
    """Periodic evaluation (and best-actor choice): comma-separated scenarios, `eval_episodes` of each."""
    eval_episodes: int = 5
    """Episodes per periodic evaluation, of each scenario."""
    checkpoint_every: int = 5_000
    """Updates between checkpoints (RUN_DIR/checkpoint.pt, which `--resume` continues from)."""
    ddpg: DDPGConfig = field(default_factory=lambda: DDPGConfig(critic_lr=1e-3, tau=0.01))
    """Table 1 except the critic's learning rate: with Adam, a critic lr of 1e-5 moves Q by ~1e-5
    per step and cannot reach returns of -20..-100 within the 30-minute budget; 1e-3 (the usual
    DDPG value) does. tau = 0.01, the faster of the two usual values (0.001, 0.01)."""


def actor_dim(variant: str) -> int:
    """The actor's input size of a training variant."""
    return {"hnrn": ACTOR_BEAMS, "plus": ACTOR_BEAMS + PLUS_EXTRA, "memory": MEMORY_DIM}[variant]


CRITIC_EXTRA = PLUS_EXTRA
"""Critic-only inputs of the asymmetric variant: the columns hnrn-plus' actor adds to the scan."""


def critic_features(obs) -> np.ndarray:
    """(N, CRITIC_EXTRA): the target controller's command and the robot's velocity over its limits."""
    return command_and_velocity(obs, target_velocity(obs.pose, obs.goal))


class Trainer:
    """Holds the DDPG agent, the worlds and their policies; `run()` trains, resumable."""

    def __init__(self, cfg: TrainConfig, hazard: HazardModel | None, run_dir: Path, log=None, eval_fn: Callable | None = None,
                 sampler: Callable | None = None):
        """`sampler(trainer)` makes the experience source (default `InProcessSampler`)."""
        self.cfg = cfg
        self.hazard = hazard
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        if cfg.variant not in VARIANTS:
            raise ValueError(f"unknown variant {cfg.variant!r}: use one of {', '.join(VARIANTS)}")
        self.critic_extra = CRITIC_EXTRA if (cfg.variant == "hnrn" and cfg.critic_sees_target) else 0
        obs_dim = actor_dim(cfg.variant)
        self.agent = DDPG(obs_dim, 2, cfg.ddpg, cfg.seed, critic_extra=self.critic_extra)
        self.rng = np.random.default_rng(cfg.seed + 7)
        self.log = log
        self.eval_fn = eval_fn
        self.steps = 0
        self.episodes = 0
        self.wall_offset = 0.0
        self.best = (-1.0, -1)
        self.best_key = (-1.0, -1.0)
        self.prior_fit: dict | None = None
        """What the imitation of cfg.prior gave (rows, episodes, mse), once it ran."""
        self.history: list[dict] = []
        self.command: str = command_line()
        """The command line that started this run (a resume restores it from the checkpoint)."""
        self.ended: str | None = None
        """Why the sampler ended the run early (None: it did not)."""
        self.sampler = (sampler or InProcessSampler)(self)
        """Where the rows come from (samplers.py): worlds in this process, or a fleet of agents."""

    # --- experience ---------------------------------------------------------------------
    def noise_std(self) -> float:
        """The exploration noise std now: `noise` decaying linearly to `noise_final` over `updates`."""
        return noise_at(self.cfg.noise, self.cfg.noise_final, self.agent.updates, self.cfg.updates)

    def step_worlds(self) -> float:
        """One step of the sampler's worlds (rows added to the agent); the mean reward of its rows."""
        if self.steps % self.cfg.sync_every == 0:
            self.sampler.set_actor(self.agent.actor_params(), self.agent.updates)
        r = self.sampler.step()
        self.steps += 1
        return r

    # --- loop -------------------------------------------------------------------------------
    def evaluate(self) -> dict | None:
        """The periodic evaluation's metrics (`aggregate` of its episodes), None without eval_fn."""
        if self.eval_fn is None:
            return None
        return self.eval_fn(NumpyActor.from_params(self.agent.actor_params()))

    def provenance(self) -> tuple[str, dict]:
        """(command, extra) for the MANIFEST: the command line that started the run and, when this
        process resumed it, its own command as `resumed_by`."""
        now = command_line()
        return self.command, ({} if self.command == now else {"resumed_by": now})

    def checkpoint(self, wall_s: float) -> None:
        extra = {"steps": self.steps, "episodes": self.episodes, "wall_s": wall_s, "best": list(self.best), "best_key": list(self.best_key), "command": self.command,
                 "prior_fit": self.prior_fit, "world_episodes": list(getattr(self.sampler, "world_episodes", [])),
                 "learner_world_episodes": list(getattr(self.sampler, "learner_world_episodes", [])),
                 "behaviour_updates": self.sampler.behaviour_updates,
                 "rng": self.rng.bit_generator.state, "train_config": asdict(self.cfg)}
        self.agent.save(self.run_dir / "checkpoint.pt", extra)

    def resume(self) -> bool:
        path = self.run_dir / "checkpoint.pt"
        if not path.exists():
            return False
        extra = self.agent.load(path)
        self.steps = int(extra.get("steps", 0))
        self.episodes = int(extra.get("episodes", 0))
        self.wall_offset = float(extra.get("wall_s", 0.0))
        self.best = tuple(extra.get("best", (-1.0, -1)))
        self.best_key = tuple(extra.get("best_key", (self.best[0], -1.0)))
        self.command = extra.get("command") or self.command
        self.prior_fit = extra.get("prior_fit")
        if "rng" in extra:
            self.rng.bit_generator.state = extra["rng"]
        if extra.get("world_episodes") and hasattr(self.sampler, "world_episodes"):
            # every world goes on with its next layout, none repeated
            done = list(extra["world_episodes"])
            self.sampler.world_episodes = (done + [0] * self.cfg.worlds)[:self.cfg.worlds]
        if extra.get("learner_world_episodes") and hasattr(self.sampler, "learner_world_episodes"):
            self.sampler.learner_world_episodes = extra["learner_world_episodes"]
        self.sampler.behaviour_updates = int(extra.get("behaviour_updates", self.agent.updates))
        self.sampler.set_actor(self.agent.actor_params(), self.agent.updates)  # the resumed actor drives
        self.sampler.reset()
        return True

    def apply_prior(self) -> None:
        """Imitate cfg.prior once, before the first update, and evaluate the imitated actor (the
        update-0 row of the curve, a candidate for the best actor like any later one)."""
        if not self.cfg.prior or self.prior_fit is not None or self.agent.updates:
            return
        if self.cfg.prior == "orca":
            self.prior_fit = distill_orca(self.agent, self.hazard, self.cfg, self.log_line)
        else:
            from hnrn_core.training.prior import start_from_prior

            fit = start_from_prior(self.agent, self.cfg.prior, self.hazard, self.cfg.scenario_mix,
                                   self.cfg.prior_episodes, self.cfg.prior_updates, self.cfg.seed + 11)
            self.prior_fit = {"prior": self.cfg.prior, "rows": fit.rows, "episodes": fit.episodes, "mse": fit.mse}
        params = self.agent.actor_params()
        # Kept so that what DDPG added can be measured against the imitation alone.
        NumpyActor.from_params(params).save_npz(self.run_dir / "actor_prior.npz")
        self.sampler.set_actor(params, 0)
        summary = self.evaluate()
        if summary is not None:
            self._consider_best(summary, 0)
            self._record({"update": 0, "wall_s": time.time() - self._t0, "actor_loss": float("nan"),
                          "critic_loss": float("nan"), "reward": float("nan"),
                          "eval_success_rate": float(summary["success_rate"]),
                          "eval_robot_success_rate": float(summary["robot_success_rate"])})

    def log_line(self, row: dict) -> None:
        """A progress line of a long phase (the distillation's rounds), to stderr."""
        import json
        import sys

        print(json.dumps(row), file=sys.stderr, flush=True)

    def _record(self, row: dict) -> None:
        """One curve row: kept in `history` and written to the CSV log."""
        self.history.append(row)
        if self.log is not None:
            self.log.write(**row)

    def _consider_best(self, summary: dict, u: int) -> None:
        key = evaluation_key(summary)
        if key >= tuple(self.best_key):
            self.keep_best(NumpyActor.from_params(self.agent.actor_params()), key, u)

    def keep_best(self, actor: NumpyActor, key: tuple, u: int) -> None:
        """`actor` (of update u, evaluated to `key`) becomes the run's best: RUN_DIR/actor_best.npz."""
        self.best, self.best_key = (key[0], u), tuple(key)
        actor.save_npz(self.run_dir / "actor_best.npz")

    def anchor_weight(self) -> float:
        """The anchor's weight for the next updates: the configured one, raised to
        `stale_anchor_weight` while the robots' actor lags the trainer's by over `stale_after`
        updates (a run without an anchor keeps none)."""
        w = self.cfg.ddpg.anchor_weight
        lag = self.agent.updates - self.sampler.behaviour_updates
        return max(w, self.cfg.stale_anchor_weight) if w and lag > self.cfg.stale_after else w

    def run(self, progress=None) -> dict:
        t0 = self._t0 = time.time() - self.wall_offset
        self.apply_prior()
        stopped = None
        try:
            self._loop(progress)
        except KeyboardInterrupt as exc:  # Ctrl-C or SIGTERM: keep what was learned, then stop as asked
            stopped = exc
        finally:
            self.sampler.close()
        wall = time.time() - t0
        self.checkpoint(wall)
        NumpyActor.from_params(self.agent.actor_params()).save_npz(self.run_dir / "actor_final.npz")
        if stopped is not None:
            raise stopped
        return {"updates": self.agent.updates, "wall_s": wall, "steps": self.steps, "best": self.best,
                "transitions": self.agent.buffer.added, **({"prior_fit": self.prior_fit} if self.prior_fit else {}),
                **self.sampler.stats(), **({"sampler_ended": self.ended} if self.ended else {})}

    def _loop(self, progress) -> None:
        cfg, t0 = self.cfg, self._t0
        losses: list[dict] = []
        rewards: list[float] = []
        last_log = self.agent.updates
        while self.agent.updates < cfg.updates and time.time() - t0 < cfg.max_wall_s:
            try:
                rewards.append(self.step_worlds())
            except SamplerEnded as exc:
                self.ended = str(exc)
                break
            if len(self.agent.buffer) < max(cfg.learning_starts, cfg.ddpg.batch_size):
                continue
            before = self.agent.updates
            losses.append(self.agent.update(cfg.updates_per_step, train_actor=self.agent.updates >= cfg.critic_warmup,
                                            anchor_weight=self.anchor_weight()))
            u = self.agent.updates
            if progress is not None:
                progress.update(u - before)
            wall = time.time() - t0
            ev, ev_robots = float("nan"), float("nan")
            summary = self.evaluate() if cfg.eval_every and (u // cfg.eval_every) > (before // cfg.eval_every) else None
            if summary is not None:
                ev, ev_robots = float(summary["success_rate"]), float(summary["robot_success_rate"])
                if not self.sampler.chooses_best:
                    self._consider_best(summary, u)
                self.sampler.offer(self.agent.actor_params(), u)
            if u - last_log >= cfg.log_every or np.isfinite(ev):
                row = {"update": u, "wall_s": wall,
                       "actor_loss": float(np.mean([l["actor_loss"] for l in losses])) if losses else float("nan"),
                       "critic_loss": float(np.mean([l["critic_loss"] for l in losses])) if losses else float("nan"),
                       "reward": float(np.nanmean(rewards)) if rewards else float("nan"),
                       "eval_success_rate": ev,
                       # Fraction of the evaluation's robots that arrived: it moves long before a
                       # whole episode of 20 robots succeeds.
                       "eval_robot_success_rate": ev_robots}
                self._record(row)
                if progress is not None:
                    progress.set_postfix(actor=f"{row['actor_loss']:.3f}", critic=f"{row['critic_loss']:.4f}",
                                         reward=f"{row['reward']:.3f}", best=f"{self.best[0]:.2f}")
                losses, rewards, last_log = [], [], u
            if cfg.checkpoint_every and (u // cfg.checkpoint_every) > (before // cfg.checkpoint_every):
                self.checkpoint(wall)
