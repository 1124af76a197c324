"""Where the trainer's experience comes from. `Trainer` (ddpg_loop.py) is one recipe: the
DDPG update, the reward, the prior and its anchor, checkpoints, the periodic evaluation and the
best-actor choice; a sampler only makes rows. Two exist:

- `InProcessSampler` (here): `cfg.worlds` worlds stepped side by side in this process, every
  robot running the behaviour policy.
- `services.fleet_sampler.FleetSampler`: agent processes over Zenoh fed by world services; the
  trainer process is their learner.

The interface (duck-typed):
- `step() -> float`: add one step of every world's rows (robots in index order) to
  `trainer.agent`; the mean reward of the rows added (NaN for none).
- `set_actor(params, updates)`: the trainer's current actor, every `sync_every` steps. The
  in-process policies take it; the fleet ignores it (its agents only get checked actors).
- `offer(params, updates)`: the trainer's current actor, after each periodic evaluation. The
  fleet publishes it when it beats the one its agents run on an evaluation of both on the same
  fresh seeds (services/fleet_sampler.py says why); in-process nothing happens.
- `reset()`: fresh worlds (after a resume); `stats() -> dict`; `close()`.
- `behaviour_updates`: the trainer's update count of the actor the robots run (the anchor holds
  tighter while it lags: TrainConfig.stale_anchor_weight).
- `chooses_best`: False, the trainer's best actor is its best periodic evaluation; True (the
  fleet), the best is the actor the agents run, each of which beat the one before on fresh seeds.

Both make the same rows from the same seed: scenario seeds from `transitions.episode_seed`, each
robot's exploration noise from its own generator (`transitions.PerRobotNoise`, the agent's own),
the reward and termination from `transitions.RewardSpec`.
"""

from __future__ import annotations

import numpy as np

from hnrn_core.policies.base import to_cmd_vel
from hnrn_core.policies.hnrn import ActorOnlyPolicy, HNRNPlusPolicy, HNRNPolicy, residual_input
from hnrn_core.policies.numpy_actor import NumpyActor, actor_input
from hnrn_core.policies.target import target_velocity
from hnrn_core.rollout import observe
from hnrn_core.training.memory import memory_student
from hnrn_core.training.training_scenarios import training_scenario
from hnrn_core.training.transitions import (PerRobotNoise, RewardSpec, Transition, episode_seed, goal_distance,
                                           train_seed_base)
from hnrn_core.world import World


class SamplerEnded(Exception):
    """A sampler can give no more rows (its fleet stopped): the trainer ends the run there, with
    its checkpoint and export, and says why."""


def reward_spec(cfg) -> RewardSpec:
    """The RewardSpec of a TrainConfig."""
    return RewardSpec(variant=cfg.variant, collision_penalty=float(cfg.collision_penalty),
                      reward_range_m=cfg.reward_range_m, collision_terminal=bool(cfg.collision_terminal),
                      episode_steps=int(cfg.episode_steps))


class InProcessSampler:
    """`worlds` worlds in this process (default `trainer.cfg.worlds`); world k's e-th layout has
    the scenario seed `episode_seed(train_seed_base(seed), first_world + k, e)`, its scenario
    drawn from the mix by `trainer.rng`."""

    def __init__(self, trainer, worlds: int | None = None, first_world: int = 0):
        self.trainer = trainer
        self.cfg = trainer.cfg
        self.n_worlds = int(self.cfg.worlds if worlds is None else worlds)
        self.first_world = int(first_world)
        self.reward = reward_spec(self.cfg)
        self.base = train_seed_base(self.cfg.seed)
        self.world_episodes = [0] * self.n_worlds
        self.behaviour = trainer.agent.actor_params()
        """The actor the robots run: the trainer's as of its last `set_actor` (a new layout's
        policy too, as a fleet's agents keep theirs from one episode to the next)."""
        self.behaviour_updates = trainer.agent.updates
        self.reset()

    # --- worlds -----------------------------------------------------------------------------
    def _policy(self, seed: int):
        cfg, t = self.cfg, self.trainer
        actor = NumpyActor.from_params(self.behaviour)
        if cfg.behaviour == "actor":
            return ActorOnlyPolicy(actor, cfg.noise, seed)
        if cfg.variant == "memory":
            return memory_student(actor, t.hazard, cfg.lambda_mode, exploration_noise=cfg.noise, seed=seed,
                                  noise_correlation=cfg.noise_correlation)
        cls = HNRNPlusPolicy if cfg.variant == "plus" else HNRNPolicy
        return cls(actor, t.hazard, lambda_mode=cfg.lambda_mode, exploration_noise=cfg.noise, seed=seed,
                   noise_correlation=cfg.noise_correlation)

    def _new_slot(self, k: int) -> dict:
        t = self.trainer
        seed = episode_seed(self.base, self.first_world + k, self.world_episodes[k])
        self.world_episodes[k] += 1
        name = self.cfg.scenario_mix[int(t.rng.integers(len(self.cfg.scenario_mix)))]
        world = World(training_scenario(name, seed))
        policy = self._policy(seed)
        policy.reset(world.n_robots, seed)
        noise = PerRobotNoise(world.n_robots, seed, self.cfg.noise_correlation)
        noise.install(policy)
        t.episodes += 1
        movers = t.rng.random(world.n_robots) < self.cfg.movers
        return {"world": world, "policy": policy, "noise": noise, "t": 0, "obs": observe(world), "movers": movers}

    def reset(self) -> None:
        self.slots = [self._new_slot(k) for k in range(self.n_worlds)]

    chooses_best = False

    def set_actor(self, params, updates: int) -> None:
        self.behaviour, self.behaviour_updates = params, int(updates)
        for slot in self.slots:
            slot["policy"].set_actor_params(params, updates)

    def offer(self, params, updates: int) -> None:
        pass

    def stats(self) -> dict:
        return {}

    def close(self) -> None:
        pass

    def step(self) -> float:
        """One step of every world; returns the mean reward of the rows added."""
        from hnrn_core.training.ddpg_loop import critic_features

        cfg, t = self.cfg, self.trainer
        rewards = []
        noise_std = t.noise_std()
        for k, slot in enumerate(self.slots):
            world, policy, obs = slot["world"], slot["policy"], slot["obs"]
            policy.exploration_noise = noise_std
            slot["noise"].active = obs.active
            action = policy.act(obs)
            movers = slot["movers"]
            if movers.any():
                action[movers] = target_velocity(obs.pose[movers], obs.goal[movers])
            x = policy.last_actor_input
            a_col = policy.last_collision_action
            cmd = to_cmd_vel(action, world.config)
            active = obs.active
            cmd[~active] = 0.0
            d_prev = goal_distance(obs.pose, obs.goal)
            ev = world.step(cmd)
            slot["t"] += 1
            scans = world.scans()
            nobs = observe(world, scans)
            hit = np.zeros(world.n_robots, bool)
            hit[ev.collided] = True
            arrived = np.zeros(world.n_robots, bool)
            arrived[ev.arrived] = True
            cap = slot["t"] % cfg.episode_steps == 0
            r, terminated = self.reward(d_prev, goal_distance(nobs.pose, nobs.goal), arrived, hit, world.state.w,
                                        scans, nobs.range_max_m)
            if cfg.variant == "plus":
                nx = residual_input(nobs, target_velocity(nobs.pose, nobs.goal))
            elif cfg.variant == "memory":
                nx = policy.peek_actor_input(nobs)
            else:
                nx = actor_input(scans, nobs.range_max_m)
                if t.critic_extra:
                    x = np.concatenate([x, critic_features(obs)], axis=1)
                    nx = np.concatenate([nx, critic_features(nobs)], axis=1)
            truncated = (arrived | cap) & ~terminated
            a = active & ~movers
            t.agent.add(Transition(x[a], a_col[a], r[a], nx[a], terminated[a], truncated[a]))
            rewards.append(r[a])
            if slot["t"] >= max(cfg.world_steps, cfg.episode_steps) or world.all_done:
                self.slots[k] = self._new_slot(k)
            else:
                slot["obs"] = nobs
        rows = np.concatenate(rewards) if rewards else np.zeros(0)
        return float(rows.mean()) if rows.size else float("nan")


class WithLearnerWorlds:
    """A fleet's rows and on-policy rows of the learner's own: `worlds` worlds stepped in the
    learner's process with the trainer's current actor (an `InProcessSampler`, its worlds
    numbered after the fleet's so their scenario seeds differ), one step of them after each of
    the fleet's.

    Why: a fleet's agents run only actors that beat theirs on a check, so its rows are of a
    behaviour the trainer's actor may have left; an actor whose early versions all fall short of
    the prior then learns from the prior's rows alone and drifts (docs/benchmarks.md, Learning).
    In-process, acting with those early actors is what corrects them. The learner's worlds give
    that correction without ever sending an unchecked actor to the fleet. Everything else (the
    publication check, the run's best, the anchor's lag) is the fleet's."""

    chooses_best = True

    def __init__(self, trainer, fleet, worlds: int):
        self.fleet = fleet
        self.own = InProcessSampler(trainer, worlds, first_world=len(fleet.worlds))
        self.own_rows = 0

    @property
    def behaviour_updates(self) -> int:
        return self.fleet.behaviour_updates

    @behaviour_updates.setter
    def behaviour_updates(self, updates: int) -> None:
        self.fleet.behaviour_updates = updates

    @property
    def world_episodes(self) -> list[int]:
        return self.fleet.world_episodes

    @world_episodes.setter
    def world_episodes(self, episodes: list[int]) -> None:
        self.fleet.world_episodes = episodes

    @property
    def learner_world_episodes(self) -> list[int]:
        """Layouts each of the learner's own worlds has started: kept in the checkpoint, so a
        resumed run goes on with new scenario seeds rather than repeating them."""
        return self.own.world_episodes

    @learner_world_episodes.setter
    def learner_world_episodes(self, episodes: list[int]) -> None:
        self.own.world_episodes = (list(episodes) + [0] * self.own.n_worlds)[:self.own.n_worlds]

    def step(self) -> float:
        """The fleet's step, then one of the learner's worlds; the mean of the two mean rewards."""
        agent = self.own.trainer.agent
        fleet_r = self.fleet.step()
        before = agent.buffer.added
        own_r = self.own.step()
        self.own_rows += agent.buffer.added - before
        means = [r for r in (fleet_r, own_r) if not np.isnan(r)]
        return float(np.mean(means)) if means else float("nan")

    def set_actor(self, params, updates: int) -> None:
        self.own.set_actor(params, updates)  # the fleet ignores it: its agents get checked actors only

    def offer(self, params, updates: int) -> None:
        self.fleet.offer(params, updates)

    def reset(self) -> None:
        self.fleet.reset()
        self.own.reset()

    def stats(self) -> dict:
        out = self.fleet.stats()
        out.setdefault("fleet", {})["learner_worlds"] = {"worlds": self.own.n_worlds, "rows": self.own_rows,
                                                        "episodes": sum(self.own.world_episodes)}
        return out

    def close(self) -> None:
        self.fleet.close()
