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
    """`trainer.cfg.worlds` worlds in this process; world k's e-th layout has the scenario seed
    `episode_seed(train_seed_base(seed), k, e)`, its scenario drawn from the mix by `trainer.rng`."""

    def __init__(self, trainer):
        self.trainer = trainer
        self.cfg = trainer.cfg
        self.reward = reward_spec(self.cfg)
        self.base = train_seed_base(self.cfg.seed)
        self.world_episodes = [0] * self.cfg.worlds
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
        seed = episode_seed(self.base, k, self.world_episodes[k])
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
        self.slots = [self._new_slot(k) for k in range(self.cfg.worlds)]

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
