"""PettingZoo parallel API over `World`, so RL users can plug in their own learners.

    env = parallel_env(scenario="circle-8", seed=0)
    obs, infos = env.reset(seed=0)
    obs, rewards, terminations, truncations, infos = env.step({a: env.action_space(a).sample() for a in env.agents})

Agents are "robot_0" ... "robot_{N-1}". An agent leaves `env.agents` when it arrives or
collides (terminated) or when the episode reaches `max_cycles` steps (truncated); its robot
stays in the world as a stopped obstacle. Actions are normalized (v_x, v_z) in [-1, 1]^2,
scaled by `policies.base.to_cmd_vel` exactly as every other policy's; each step is one
`World.step` (the one way to step a world). The reward is the project's hybrid navigation
reward (`training.hybrid_reward.HybridReward`, Long et al. 2018); pass `reward=` any callable
with its signature to train on something else.
"""

from __future__ import annotations

import functools
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from hnrn_core.config import WorldConfig
from hnrn_core.policies.base import to_cmd_vel
from hnrn_core.rollout import EVAL_CAP_S
from hnrn_core.scenarios import make_scenario
from hnrn_core.training.hybrid_reward import HybridReward
from hnrn_core.world import World


def robot_frame_goal(pose: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """Target position (N, 2) in each robot's frame: x ahead, y to the left, metres."""
    dx, dy = goal[:, 0] - pose[:, 0], goal[:, 1] - pose[:, 1]
    c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
    return np.stack([c * dx + s * dy, -s * dx + c * dy], axis=1)


BACKENDS = ("fast", "pybullet", "pybullet-wheeled")
"""World (numba laser), PyBulletWorld with the kinematic base, or with the wheeled dynamic base."""


class NavigationParallelEnv(ParallelEnv):
    """N robots of one scenario family; each agent observes its scan, target and velocity."""

    metadata = {"name": "hnrn_navigation_v0", "render_modes": [], "is_parallelizable": True}

    def __init__(self, scenario: str = "circle-8", seed: int = 0, config: WorldConfig | None = None,
                 max_cycles: int | None = None, reward=None, flat_obs: bool = False,
                 backend: str = "fast"):
        self.scenario_name = scenario
        self.config = config or WorldConfig()
        self.max_cycles = int(max_cycles if max_cycles is not None else round(EVAL_CAP_S / self.config.dt_s))
        self.reward = reward or HybridReward()
        self.flat_obs = flat_obs
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
        self.backend = backend
        self._seed = int(seed)
        self._next_seed = self._seed
        first = make_scenario(scenario, self._seed)
        self.n_robots = first.n_robots
        self.possible_agents = [f"robot_{i}" for i in range(self.n_robots)]
        self.agents: list[str] = []
        self.render_mode = None
        self.world: World | None = None
        lid, cfg = self.config.lidar, self.config
        reach = 2.0 * np.sqrt(2.0) * first.arena_half_m
        self._obs_space = spaces.Dict({
            "scan": spaces.Box(lid.range_min_m, lid.range_max_m, (lid.n_beams,), np.float32),
            "goal": spaces.Box(-reach, reach, (2,), np.float32),
            "velocity": spaces.Box(np.array([-cfg.v_max_mps, -cfg.w_max_rps], np.float32),
                                   np.array([cfg.v_max_mps, cfg.w_max_rps], np.float32), dtype=np.float32),
        })
        self._keys = list(self._obs_space.spaces)  # Dict's own key order, which flatten_space follows
        if flat_obs:
            self._obs_space = spaces.flatten_space(self._obs_space)
        self._act_space = spaces.Box(-1.0, 1.0, (2,), np.float32)

    @functools.lru_cache(maxsize=None)
    def observation_space(self, agent: str) -> spaces.Space:
        return self._obs_space

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent: str) -> spaces.Space:
        return self._act_space

    def _make_world(self, scenario) -> World:
        if self.backend.startswith("pybullet"):
            from hnrn_core.pybullet_world import PyBulletWorld

            if self.world is not None:
                self.world.close()
            return PyBulletWorld(scenario, self.config, base="wheeled" if self.backend == "pybullet-wheeled" else "kinematic")
        return World(scenario, self.config)

    def reset(self, seed: int | None = None, options: dict | None = None):
        """Lay out the scenario for `seed`; without a seed, the next one after the last reset."""
        episode_seed = self._next_seed if seed is None else int(seed)
        self._next_seed = episode_seed + 1
        scenario = make_scenario(self.scenario_name, episode_seed)
        if scenario.n_robots != self.n_robots:
            raise ValueError(f"{self.scenario_name} changed its robot count between seeds")
        self.world = self._make_world(scenario)
        self.episode_seed = episode_seed
        self.agents = list(self.possible_agents)
        self._steps = 0
        self._dist = self._goal_distance()
        obs = self._observe(self.world.scans())
        return {a: obs[i] for i, a in enumerate(self.possible_agents)}, {a: self._info(i) for i, a in enumerate(self.possible_agents)}

    def step(self, actions: dict):
        if self.world is None:
            raise RuntimeError("call reset() before step()")
        live = list(self.agents)
        index = {a: i for i, a in enumerate(self.possible_agents)}
        unknown = set(actions) - set(index)
        if unknown:
            raise KeyError(f"unknown agent ids {sorted(unknown)}; agents are robot_0..robot_{self.n_robots - 1}")
        missing = [a for a in live if a not in actions]
        if missing:
            raise KeyError(f"no action for live agents {missing}")
        action = np.zeros((self.n_robots, 2))
        for a in live:
            action[index[a]] = np.asarray(actions[a], dtype=np.float64).reshape(2)
        cmd = to_cmd_vel(action, self.config)
        world = self.world
        world.step(cmd)
        self._steps += 1
        st = world.state
        dist = self._goal_distance()
        newly = st.done_step == st.step
        # the command actually applied this step (st.w is zeroed for robots that just stopped)
        rewards = self.reward(self._dist, dist, st.arrived & newly, st.collided & newly, cmd[:, 1])
        self._dist = dist
        obs = self._observe(world.scans())
        truncate = self._steps >= self.max_cycles
        out = ({}, {}, {}, {}, {})
        for a in live:
            i = index[a]
            out[0][a] = obs[i]
            out[1][a] = float(rewards[i])
            out[2][a] = bool(st.arrived[i] or st.collided[i])
            out[3][a] = bool(truncate and not out[2][a])
            out[4][a] = self._info(i)
        self.agents = [a for a in live if not (out[2][a] or out[3][a])]
        return out

    def _goal_distance(self) -> np.ndarray:
        st = self.world.state
        return np.hypot(st.goal[:, 0] - st.x, st.goal[:, 1] - st.y)

    def _observe(self, scans: np.ndarray) -> list:
        st = self.world.state
        goal = robot_frame_goal(st.pose(), st.goal).astype(np.float32)
        limits = np.array([self.config.v_max_mps, self.config.w_max_rps])
        # (the wheeled pybullet base measures its velocity: it may overshoot the limits a little)
        vel = np.clip(np.stack([st.v, st.w], axis=1), -limits, limits).astype(np.float32)
        parts = {"scan": scans.astype(np.float32), "goal": goal, "velocity": vel}
        if self.flat_obs:
            return list(np.concatenate([parts[k] for k in self._keys], axis=1))
        return [{k: parts[k][i] for k in self._keys} for i in range(self.n_robots)]

    def _info(self, i: int) -> dict:
        st = self.world.state
        return {"arrived": bool(st.arrived[i]), "collided": bool(st.collided[i]),
                "distance_to_goal_m": float(self._dist[i]), "step": int(st.step)}

    def state(self) -> np.ndarray:
        """Global state (N, 5): x, y, yaw, v, w of every robot (for centralized critics)."""
        st = self.world.state
        return np.stack([st.x, st.y, st.yaw, st.v, st.w], axis=1).astype(np.float32)

    def close(self) -> None:
        if self.world is not None and hasattr(self.world, "close"):
            self.world.close()


def parallel_env(scenario: str = "circle-8", seed: int = 0, **kwargs) -> NavigationParallelEnv:
    """The PettingZoo parallel environment of one scenario family (see NavigationParallelEnv)."""
    return NavigationParallelEnv(scenario=scenario, seed=seed, **kwargs)


def env(scenario: str = "circle-8", seed: int = 0, **kwargs):
    """The same environment through PettingZoo's AEC (turn-by-turn) API, for libraries that want it."""
    from pettingzoo.utils.conversions import parallel_to_aec

    return parallel_to_aec(parallel_env(scenario, seed, **kwargs))
