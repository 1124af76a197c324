"""ORCA baselines (RVO2 through pyrvo), turned into differential-drive commands.

ORCA is holonomic and centralized in what it sees: every robot knows the true positions and
velocities of the others (as in the paper). Each control step we write the robots' true
state into an RVO2 simulator, let RVO2 compute each robot's collision-free velocity, and
steer the differential drive towards it (`holonomic_to_action`). Static obstacles and the
arena walls come from the scenario (`set_scenario`, which `run_episode` calls).

Two configurations: `make_orca_paper` (the paper's Table 1) and `make_orca_tuned` (a time
horizon that anticipates, each robot's own radius plus a margin, stopped robots as obstacles).
Note: never print a `pyrvo.Vector2` (it crashed the interpreter); read `.x`/`.y`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from hnrn_core.config import WorldConfig
from hnrn_core.geometry import box_corners, wrap_angle
from hnrn_core.policies.base import Observation, PolicyBase
from hnrn_core.scenarios.base import ARENA_HALF_M, Obstacles, Scenario

CIRCLE_POLYGON_SIDES = 12
FEASIBLE_TOL_MPS = 1e-4
STOPPED_SIDES = 8
"""A stopped robot becomes an octagon (a hexagon measured worse on seeds 1100-1109: 7/10 vs 9/10
successes on random-32)."""


@dataclass(frozen=True)
class OrcaConfig:
    """RVO2 agent parameters and the (v, w) conversion."""

    max_speed_mps: float = 1.0
    """RVO2 max speed; also the preferred speed towards the target."""
    max_neighbors: int = 10
    neighbor_dist_m: float = 2.0
    radius_m: float | None = 0.5
    """RVO2 agent radius for every robot; None: each robot's own radius + `radius_margin_m`."""
    radius_margin_m: float = 0.0
    time_horizon_s: float = 0.1
    time_horizon_obst_s: float = 0.1
    heading_gain: float = 2.0
    """w = heading_gain * heading error (rad/s per rad), then clipped to w_max."""
    stopped_as_obstacles: bool = False
    """Robots that arrived or collided become static polygons (ORCA otherwise expects them to
    take half of the avoidance, which a stopped robot never does)."""
    walls: bool = True
    """The arena border as an RVO2 bounding polygon."""
    pref_perturbation_mps: float = 0.0
    """Random perturbation (uniform direction, uniform size up to this) added to the preferred
    velocity each step, as RVO2's own examples do: it breaks the perfect symmetries of
    circle-N in which reciprocal agents only slow down towards the centre."""
    pref_bias_rad: float = 0.0
    """Turn every preferred velocity by this angle (a "keep right" convention; 0 = none)."""
    stuck_speed_mps: float = 0.0
    """Deadlock recovery (ours; 0 = off): a robot whose ORCA velocity stays below this for
    `stuck_steps` steps heads `detour_rad` to one side of its target (random side) for
    `detour_steps` steps. ORCA alone stays pinned when every velocity that leaves a cluster
    points away from the target (the allowed cone excludes the preferred velocity)."""
    stuck_steps: int = 10
    detour_steps: int = 15
    detour_rad: float = math.pi / 2
    feasible_forward: bool = False
    """Forward speed = the largest speed along the heading that satisfies this robot's ORCA
    half-planes (a differential drive cannot move sideways; the plain projection of ORCA's
    velocity on the heading may leave the collision-free set). False: the plain projection."""


PAPER = OrcaConfig()
"""Table 1: max speed 1, max neighbors 10, neighbor distance 2, radius 0.1 + protect radius 0.4,
time horizon 0.1 s (the paper gives no obstacle horizon; we use the same 0.1 s)."""

TUNED = OrcaConfig(radius_m=None, radius_margin_m=0.02, time_horizon_s=2.0, time_horizon_obst_s=1.0,
                   neighbor_dist_m=4.0, max_neighbors=16, heading_gain=3.0, stopped_as_obstacles=True,
                   pref_bias_rad=-0.2, feasible_forward=True, stuck_speed_mps=0.05, detour_steps=30)
"""Chosen with `python -m tools.tune_orca` (one parameter at a time, 20 episodes, seeds 1000+)
and a check of the combined choice on seeds 1100-1129 (never the evaluation seeds 0..E-1)."""


def holonomic_to_action(velocity_xy: np.ndarray, yaw: np.ndarray, config: WorldConfig,
                        heading_gain: float) -> np.ndarray:
    """Holonomic velocities (N, 2) world frame -> normalized (v, w) actions (N, 2) in [-1, 1].

    Forward speed is the projection of the desired velocity on the heading, never negative
    (no reverse: the laser-based methods do not reverse either); the turn rate is proportional
    to the heading error. A robot asked to stand still (|u| ~ 0) stands still.
    """
    u = np.asarray(velocity_xy, dtype=np.float64).reshape(-1, 2)
    speed = np.hypot(u[:, 0], u[:, 1])
    still = speed < 1e-6
    err = np.where(still, 0.0, wrap_angle(np.arctan2(u[:, 1], u[:, 0]) - np.asarray(yaw, dtype=np.float64)))
    v = np.clip(speed * np.maximum(np.cos(err), 0.0), 0.0, config.v_max_mps)
    w = np.clip(heading_gain * err, -config.w_max_rps, config.w_max_rps)
    return np.stack([v / config.v_max_mps, w / config.w_max_rps], axis=1)


def feasible_forward_speed(lines: list[tuple[tuple[float, float], tuple[float, float]]], heading: np.ndarray,
                           speed_max: float) -> float:
    """One robot's `feasible_forward_speeds` (lines as pyrvo returns them: (direction, point))."""
    if not lines:
        return max(float(speed_max), 0.0)
    arr = np.asarray(lines, dtype=np.float64)[None]  # (1, L, 2, 2)
    return float(feasible_forward_speeds(arr[:, :, 0], arr[:, :, 1], np.ones(arr.shape[:2], bool),
                                         np.asarray(heading, dtype=np.float64)[None], np.array([speed_max]))[0])


def feasible_forward_speeds(directions: np.ndarray, points: np.ndarray, valid: np.ndarray, heading: np.ndarray,
                            speed_max: np.ndarray) -> np.ndarray:
    """Largest s in [0, speed_max] with s * heading inside every ORCA half-plane, per robot.

    directions, points (N, L, 2) and valid (N, L): each robot's ORCA lines, padded; heading (N, 2).
    Velocity u is allowed when det(direction, point - u) <= 0 (RVO2's convention). When no s
    is allowed: the s in [0, speed_max] whose worst violation is least (RVO2's fallback idea).
    """
    d, p = directions, points
    # violation(s) = det(d, p - s h) = a - s b; RVO2 works in float32, so allow FEASIBLE_TOL_MPS
    a = d[..., 0] * p[..., 1] - d[..., 1] * p[..., 0] - FEASIBLE_TOL_MPS
    b = d[..., 0] * heading[:, None, 1] - d[..., 1] * heading[:, None, 0]
    a = np.where(valid, a, -1e9)
    b = np.where(valid, b, 0.0)
    smax = np.maximum(np.asarray(speed_max, dtype=np.float64), 0.0)
    pos, neg = b > 1e-9, b < -1e-9
    par = ~pos & ~neg
    ratio = a / np.where(par, 1.0, b)
    lo = np.maximum(np.where(pos, ratio, -np.inf).max(axis=1, initial=-np.inf), 0.0)
    hi = np.minimum(np.where(neg, ratio, np.inf).min(axis=1, initial=np.inf), smax)
    feasible = (lo <= hi) & ~np.any(par & (a > 0.0), axis=1)
    cand = np.concatenate([np.zeros_like(smax)[:, None], smax[:, None],
                           np.clip(np.where(par, 0.0, ratio), 0.0, smax[:, None])], axis=1)  # (N, L + 2)
    worst = np.max(a[:, None, :] - cand[:, :, None] * b[:, None, :], axis=2)  # (N, L + 2)
    least = worst <= worst.min(axis=1, keepdims=True) + 1e-9
    fallback = np.where(least, cand, -np.inf).max(axis=1)
    return np.where(feasible, hi, fallback)


def circle_polygon(x: float, y: float, r: float, sides: int = CIRCLE_POLYGON_SIDES) -> list[tuple[float, float]]:
    """Counter-clockwise regular polygon that contains the circle (circumscribed)."""
    rr = r / math.cos(math.pi / sides)
    return [(x + rr * math.cos(2 * math.pi * k / sides), y + rr * math.sin(2 * math.pi * k / sides)) for k in range(sides)]


def obstacle_polygons(obstacles: Obstacles, arena_half_m: float | None) -> list[list[tuple[float, float]]]:
    """RVO2 polygons: boxes and circles counter-clockwise, the arena border clockwise (a bound)."""
    polys = [[(float(px), float(py)) for px, py in corners] for corners in box_corners(obstacles.boxes)]
    polys += [circle_polygon(float(cx), float(cy), float(r)) for cx, cy, r in obstacles.circles]
    if arena_half_m is not None:
        h = float(arena_half_m)
        polys.append([(h, h), (h, -h), (-h, -h), (-h, h)])  # clockwise: the outside is solid
    return polys


class OrcaPolicy(PolicyBase):
    """ORCA for all robots of one world, from their true states."""

    def __init__(self, config: OrcaConfig, name: str, world_config: WorldConfig | None = None):
        import pyrvo  # imported here: only ORCA needs the RVO2 extension

        self._pyrvo = pyrvo
        self.config = config
        self.name = name
        self.world_config = world_config or WorldConfig()
        self._obstacles = Obstacles()
        self._arena_half_m = ARENA_HALF_M
        self._sim = None
        self._stopped_key: bytes | None = None
        self._rng = np.random.default_rng(0)
        self._lines: dict[int, list] = {}
        self.reset(0)

    def reset(self, n_robots: int, seed: int = 0) -> None:
        self._sim = None
        self._stopped_key = None
        self._rng = np.random.default_rng([int(seed), 7])
        self._stuck = np.zeros(n_robots, dtype=np.int64)
        self._detour = np.zeros(n_robots, dtype=np.int64)
        self._detour_sign = np.ones(n_robots)

    def set_scenario(self, scenario: Scenario) -> None:
        """Static obstacles and walls of the episode about to run (true map, as ORCA assumes)."""
        self._obstacles = scenario.obstacles
        self._arena_half_m = scenario.arena_half_m
        self._sim = None

    def _radii(self, obs: Observation) -> np.ndarray:
        c = self.config
        if c.radius_m is not None:
            return np.full(obs.n_robots, c.radius_m)
        return np.asarray(obs.radius, dtype=np.float64) + c.radius_margin_m

    def _build(self, obs: Observation, stopped: np.ndarray) -> None:
        """A fresh RVO2 simulator: static polygons (+ stopped robots) and one agent per moving robot."""
        c = self.config
        sim = self._pyrvo.RVOSimulator(self.world_config.dt_s, c.neighbor_dist_m, c.max_neighbors, c.time_horizon_s,
                                       c.time_horizon_obst_s, 0.5, c.max_speed_mps)
        polys = obstacle_polygons(self._obstacles, self._arena_half_m if c.walls else None)
        radii = self._radii(obs)
        agent_rows = np.flatnonzero(~stopped) if c.stopped_as_obstacles else np.arange(obs.n_robots)
        if c.stopped_as_obstacles:
            for i in np.flatnonzero(stopped):
                polys.append(circle_polygon(float(obs.pose[i, 0]), float(obs.pose[i, 1]), float(obs.radius[i]), STOPPED_SIDES))
        for poly in polys:
            sim.add_obstacle(poly)
        if polys:
            sim.process_obstacles()
        for i in agent_rows:
            sim.add_agent((float(obs.pose[i, 0]), float(obs.pose[i, 1])), c.neighbor_dist_m, c.max_neighbors,
                          c.time_horizon_s, c.time_horizon_obst_s, float(radii[i]), c.max_speed_mps, (0.0, 0.0))
        self._sim = sim
        self._agent_rows = agent_rows

    def holonomic_velocities(self, obs: Observation) -> np.ndarray:
        """ORCA's new velocity (N, 2) for every robot (zeros for robots that are done)."""
        stopped = ~np.asarray(obs.active, bool)
        key = stopped.tobytes() if self.config.stopped_as_obstacles else b""
        if self._sim is None or key != self._stopped_key:
            self._build(obs, stopped)
            self._stopped_key = key
        sim, rows = self._sim, self._agent_rows
        pose, vel = obs.pose, obs.velocity
        heading = np.stack([np.cos(pose[:, 2]), np.sin(pose[:, 2])], axis=1) * vel[:, :1]
        to_goal = obs.goal - pose[:, :2]
        c = self.config
        ang = np.arctan2(to_goal[:, 1], to_goal[:, 0]) + c.pref_bias_rad
        if c.stuck_speed_mps > 0.0:
            if self._stuck.shape[0] != obs.n_robots:
                self.reset(obs.n_robots)
            ang = ang + np.where(self._detour > 0, self._detour_sign * c.detour_rad, 0.0)
        pref = np.stack([np.cos(ang), np.sin(ang)], axis=1) * c.max_speed_mps
        if c.pref_perturbation_mps > 0.0:
            phi = self._rng.uniform(0.0, 2 * np.pi, obs.n_robots)
            size = self._rng.uniform(0.0, c.pref_perturbation_mps, obs.n_robots)
            pref += np.stack([np.cos(phi), np.sin(phi)], axis=1) * size[:, None]
        pref[stopped] = 0.0
        for agent, i in enumerate(rows):
            sim.set_agent_position(agent, (float(pose[i, 0]), float(pose[i, 1])))
            sim.set_agent_velocity(agent, (float(heading[i, 0]), float(heading[i, 1])))
            sim.set_agent_pref_velocity(agent, (float(pref[i, 0]), float(pref[i, 1])))
        sim.do_step()
        out = np.zeros((obs.n_robots, 2))
        self._lines = {}
        for agent, i in enumerate(rows):
            v = sim.get_agent_velocity(agent)
            out[i] = (v.x, v.y)
            if c.feasible_forward:
                self._lines[i] = [sim.get_agent_orca_line(agent, k) for k in range(sim.get_agent_num_orca_lines(agent))]
        out[stopped] = 0.0
        if c.stuck_speed_mps > 0.0:
            self._update_stuck(np.hypot(out[:, 0], out[:, 1]) < c.stuck_speed_mps, ~stopped)
        return out

    def _update_stuck(self, slow: np.ndarray, active: np.ndarray) -> None:
        c = self.config
        self._detour = np.maximum(self._detour - 1, 0)
        self._stuck = np.where(slow & active & (self._detour == 0), self._stuck + 1, 0)
        start = self._stuck >= c.stuck_steps
        if start.any():
            self._detour[start] = c.detour_steps
            self._detour_sign[start] = self._rng.choice([-1.0, 1.0], int(start.sum()))
            self._stuck[start] = 0

    def act(self, obs: Observation) -> np.ndarray:
        u = self.holonomic_velocities(obs)
        action = holonomic_to_action(u, obs.pose[:, 2], self.world_config, self.config.heading_gain)
        if self.config.feasible_forward and self._lines:
            rows = np.fromiter(self._lines, dtype=np.int64)
            width = max(1, max(len(v) for v in self._lines.values()))
            pad = [((0.0, 0.0), (0.0, 0.0))]
            lines = np.array([self._lines[i] + pad * (width - len(self._lines[i])) for i in rows], dtype=np.float64)
            counts = np.array([len(self._lines[i]) for i in rows])
            valid = np.arange(width)[None, :] < counts[:, None]
            yaw = obs.pose[rows, 2]
            heading = np.stack([np.cos(yaw), np.sin(yaw)], axis=1)
            vmax = self.world_config.v_max_mps
            action[rows, 0] = feasible_forward_speeds(lines[:, :, 0], lines[:, :, 1], valid, heading, action[rows, 0] * vmax) / vmax
        return action


def make_orca_paper(world_config: WorldConfig | None = None, **overrides) -> OrcaPolicy:
    """ORCA with the paper's Table 1 parameters (radius 0.1 + protect radius 0.4 = 0.5 m)."""
    return OrcaPolicy(replace(PAPER, **overrides), "orca-paper", world_config)


def make_orca_tuned(world_config: WorldConfig | None = None, **overrides) -> OrcaPolicy:
    """ORCA tuned for this world: 2 s horizon, true radii + margin, stopped robots as obstacles."""
    return OrcaPolicy(replace(TUNED, **overrides), "orca-tuned", world_config)
