"""The fast world: N differential-drive robots in a walled arena, as arrays.

This is the one way to step a world: the in-process roll-out, the trainers, the evaluation
sweep and the Zenoh world service all call `World.step`. Kinematics are exact unicycle arcs
over one control period; collisions and arrivals are checked at the end of each step; a robot
that collided or arrived stops where it is and stays visible to the others' lasers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hnrn_core import geometry, lidar
from hnrn_core.config import LidarConfig, WorldConfig
from hnrn_core.scenarios.base import Scenario


@dataclass
class WorldState:
    """Everything that changes during an episode, one row per robot."""

    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    v: np.ndarray
    w: np.ndarray
    radius: np.ndarray
    goal: np.ndarray  # (N, 2)
    arrived: np.ndarray  # bool
    collided: np.ndarray  # bool
    lost: np.ndarray  # bool: stopped because its controller went away (distributed runs)
    path_length_m: np.ndarray
    done_step: np.ndarray  # int: step at which the robot arrived or collided, -1 before
    step: int = 0

    @property
    def n_robots(self) -> int:
        return int(self.x.shape[0])

    @property
    def done(self) -> np.ndarray:
        return self.arrived | self.collided | self.lost

    def pose(self) -> np.ndarray:
        return np.stack([self.x, self.y, self.yaw], axis=1)

    def copy(self) -> "WorldState":
        return WorldState(**{k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in self.__dict__.items()})


@dataclass(frozen=True)
class StepEvents:
    """What happened during one step."""

    arrived: np.ndarray  # indices of robots that arrived this step
    collided: np.ndarray  # indices of robots that collided this step


def integrate_unicycle(x, y, yaw, v, w, dt):
    """Exact arc integration of the unicycle model over dt (arrays of equal shape).

    The arc's chord is v dt sinc(w dt / 2) long and points along yaw + w dt / 2 (half-angle
    form of v / w (sin(yaw + w dt) - sin(yaw)), ...): the same arc, but without the v / w
    cancellation that loses digits for small nonzero w, and w = 0 needs no special case.
    """
    half = 0.5 * w * dt
    chord = v * dt * np.sinc(half / np.pi)  # np.sinc(u) = sin(pi u) / (pi u)
    mid = yaw + half
    return x + chord * np.cos(mid), y + chord * np.sin(mid), geometry.wrap_angle(yaw + w * dt)


def check_array(name: str, value, shape: tuple) -> np.ndarray:
    """Convert to float64 and check shape and finiteness, with one clear message."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinite values")
    return arr


class World:
    """The fast backend. `reset` lays out a scenario, `step` applies (v, w) commands."""

    def __init__(self, scenario: Scenario, config: WorldConfig | None = None):
        self.config = config or WorldConfig()
        self.scenario = scenario
        obs = scenario.obstacles
        self._circles = np.ascontiguousarray(obs.circles)
        self._boxes = obs.boxes
        self._segments = np.ascontiguousarray(
            np.concatenate([geometry.arena_segments(scenario.arena_half_m), geometry.box_segments(obs.boxes)])
        )
        self.state = self._initial_state()
        self._scan_buffer = np.empty((scenario.n_robots, self.config.lidar.n_beams))

    def _initial_state(self) -> WorldState:
        sc = self.scenario
        n = sc.n_robots
        return WorldState(
            x=sc.starts[:, 0].copy(),
            y=sc.starts[:, 1].copy(),
            yaw=sc.yaws.copy(),
            v=np.zeros(n),
            w=np.zeros(n),
            radius=sc.radii.copy(),
            goal=sc.goals.copy(),
            arrived=np.zeros(n, bool),
            collided=np.zeros(n, bool),
            lost=np.zeros(n, bool),
            path_length_m=np.zeros(n),
            done_step=np.full(n, -1, dtype=np.int64),
        )

    @property
    def n_robots(self) -> int:
        return self.scenario.n_robots

    def reset(self) -> WorldState:
        self.state = self._initial_state()
        return self.state

    def clip_commands(self, cmd_vel) -> np.ndarray:
        """(N, 2) commands (v m/s, w rad/s), checked and clipped to the robot limits."""
        cmd = check_array("cmd_vel", cmd_vel, (self.n_robots, 2))
        cfg = self.config
        return np.stack([np.clip(cmd[:, 0], -cfg.v_max_mps, cfg.v_max_mps), np.clip(cmd[:, 1], -cfg.w_max_rps, cfg.w_max_rps)], axis=1)

    def step(self, cmd_vel) -> StepEvents:
        """Advance one control period. Robots that are done ignore their command."""
        st = self.state
        cmd = self.clip_commands(cmd_vel)
        moving = ~st.done
        v = np.where(moving, cmd[:, 0], 0.0)
        w = np.where(moving, cmd[:, 1], 0.0)
        self._advance(v, w)
        st.step += 1

        hit = self.collisions() & moving
        goal_dist = np.hypot(st.goal[:, 0] - st.x, st.goal[:, 1] - st.y)
        arrived = moving & ~hit & (goal_dist < self.config.goal_tolerance_m)
        st.collided = st.collided | hit
        st.arrived = st.arrived | arrived
        newly = hit | arrived
        st.done_step = np.where(newly, st.step, st.done_step)
        st.v = np.where(newly, 0.0, st.v)
        st.w = np.where(newly, 0.0, st.w)
        return StepEvents(arrived=np.flatnonzero(arrived), collided=np.flatnonzero(hit))

    def _advance(self, v: np.ndarray, w: np.ndarray) -> None:
        """Move the robots over one period under (v, w) (zeros for done robots): exact arcs.

        The one place a backend changes how robots move (pybullet's wheeled base overrides it);
        the bookkeeping of `step` (collisions, arrivals, done flags) stays shared.
        """
        st = self.state
        st.x, st.y, st.yaw = integrate_unicycle(st.x, st.y, st.yaw, v, w, self.config.dt_s)
        st.v, st.w = v, w
        st.path_length_m = st.path_length_m + np.abs(v) * self.config.dt_s

    def collisions(self) -> np.ndarray:
        """Which robots touch another robot, a wall or an obstacle now (bool, N)."""
        st = self.state
        h = self.scenario.arena_half_m
        r = st.radius
        hit = (np.abs(st.x) + r > h) | (np.abs(st.y) + r > h)
        dx = st.x[:, None] - st.x[None, :]
        dy = st.y[:, None] - st.y[None, :]
        touch = np.hypot(dx, dy) < (r[:, None] + r[None, :])
        np.fill_diagonal(touch, False)
        hit |= touch.any(axis=1)
        if self._circles.shape[0]:
            c = self._circles
            d = np.hypot(st.x[:, None] - c[None, :, 0], st.y[:, None] - c[None, :, 1])
            hit |= (d < r[:, None] + c[None, :, 2]).any(axis=1)
        if self._boxes.shape[0]:
            hit |= (geometry.point_box_distance(st.x, st.y, self._boxes) < r[:, None]).any(axis=1)
        return hit

    def scans(self, which: np.ndarray | None = None) -> np.ndarray:
        """Laser scans (N, n_beams) in metres for all robots (or the masked ones; others stale)."""
        st = self.state
        lid = self.config.lidar
        mask = np.ones(self.n_robots, bool) if which is None else np.asarray(which, bool)
        lidar.cast_scans(
            st.x, st.y, st.yaw, st.radius, mask, self._circles, self._segments,
            lid.n_beams, lid.range_min_m, lid.range_max_m, self._scan_buffer,
        )
        return self._scan_buffer.copy()

    def mark_lost(self, robot: int) -> None:
        """Stop a robot whose controller went away; it stays as an obstacle."""
        st = self.state
        if not st.done[robot]:
            st.lost[robot] = True
            st.v[robot] = st.w[robot] = 0.0
            st.done_step[robot] = st.step

    @property
    def all_done(self) -> bool:
        return bool(self.state.done.all())
