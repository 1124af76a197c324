"""The one in-process stepping loop: observe -> policy -> World.step -> metrics."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from hnrn_core.metrics import EpisodeMetrics, episode_metrics
from hnrn_core.policies.base import Observation, Policy, to_cmd_vel
from hnrn_core.scenarios import make_scenario
from hnrn_core.world import World, WorldConfig


def observe(world: World, scans: np.ndarray | None = None) -> Observation:
    st = world.state
    return Observation(
        scan=world.scans() if scans is None else scans,
        pose=st.pose(),
        velocity=np.stack([st.v, st.w], axis=1),
        goal=st.goal.copy(),
        radius=st.radius.copy(),
        active=~st.done,
        range_max_m=world.config.lidar.range_max_m,
        robot_ids=np.arange(st.n_robots),
    )

EVAL_CAP_S = 60.0
"""Evaluation step cap: 60 s of simulated time."""


@dataclass
class Trajectory:
    """Poses (T+1, N, 3) and commands (T, N, 2) of one episode, for plots and replay checks."""

    poses: list = field(default_factory=list)
    commands: list = field(default_factory=list)

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array(self.poses), np.array(self.commands)


@dataclass
class EpisodeResult:
    metrics: EpisodeMetrics
    trajectory: Trajectory | None
    world: World


def run_episode(world: World, policy: Policy, seed: int = 0, max_steps: int | None = None,
                record: bool = False, on_step: Callable[[World, Observation, np.ndarray], None] | None = None) -> EpisodeResult:
    """Run one episode to completion or the cap, from the world's current (reset) state."""
    cfg = world.config
    cap = max_steps if max_steps is not None else int(round(EVAL_CAP_S / cfg.dt_s))
    policy.reset(world.n_robots, seed)
    policy.set_scenario(world.scenario)
    start = world.state.pose()[:, :2].copy()
    traj = Trajectory() if record else None
    if traj is not None:
        traj.poses.append(world.state.pose())
    steps = 0
    while steps < cap and not world.all_done:
        obs = observe(world)
        action = policy.act(obs)
        cmd = to_cmd_vel(action, cfg)
        cmd[~obs.active] = 0.0
        if on_step is not None:
            on_step(world, obs, cmd)
        world.step(cmd)
        steps += 1
        if traj is not None:
            traj.poses.append(world.state.pose())
            traj.commands.append(cmd)
    st = world.state
    straight = np.hypot(*(st.goal - start).T)
    metrics = episode_metrics(st.arrived, st.collided, st.done_step, st.path_length_m, straight, cfg.dt_s, cfg.v_max_mps, steps)
    return EpisodeResult(metrics=metrics, trajectory=traj, world=world)


def run_scenario(name: str, policy: Policy, seed: int = 0, config: WorldConfig | None = None,
                 max_steps: int | None = None, record: bool = False) -> EpisodeResult:
    return run_episode(World(make_scenario(name, seed), config), policy, seed=seed, max_steps=max_steps, record=record)
