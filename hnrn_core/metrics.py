"""Episode metrics (success, collision, timeout, time spent, path length, extra time and distance, speed) and their aggregation over episodes."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class EpisodeMetrics:
    n_robots: int
    success: bool
    """Every robot reached its target within the step cap."""
    collision_rate: float
    """Fraction of robots that touched a robot, a wall or an obstacle."""
    timeout_rate: float
    """Fraction of robots that neither arrived nor collided (lost robots count here)."""
    robot_success_rate: float
    """Fraction of robots that arrived."""
    time_spent_s: float
    """Time until the last robot arrived; NaN unless the episode succeeded."""
    path_length_m: float
    """Mean path length of the robots that arrived."""
    extra_time_s: float
    """Mean over arrived robots of arrival time minus straight-line distance / v_max."""
    mean_speed_mps: float
    """Mean over arrived robots of path length / arrival time."""
    extra_distance_m: float
    """Mean over arrived robots of path length minus straight-line distance (Long et al. 2018)."""
    steps: int


def episode_metrics(arrived, collided, done_step, path_length_m, straight_m, dt_s: float, v_max: float, steps: int) -> EpisodeMetrics:
    arrived = np.asarray(arrived, bool)
    collided = np.asarray(collided, bool)
    n = arrived.shape[0]
    t_arr = np.asarray(done_step, float) * dt_s
    success = bool(arrived.all())
    if arrived.any():
        path = float(np.mean(np.asarray(path_length_m)[arrived]))
        extra = float(np.mean(t_arr[arrived] - np.asarray(straight_m)[arrived] / v_max))
        speed = float(np.mean(np.asarray(path_length_m)[arrived] / np.maximum(t_arr[arrived], dt_s)))
        extra_m = float(np.mean(np.asarray(path_length_m)[arrived] - np.asarray(straight_m)[arrived]))
    else:
        path = extra = speed = extra_m = float("nan")
    return EpisodeMetrics(
        n_robots=n,
        success=success,
        collision_rate=float(collided.mean()),
        timeout_rate=float((~arrived & ~collided).mean()),
        robot_success_rate=float(arrived.mean()),
        time_spent_s=float(t_arr.max()) if success else float("nan"),
        path_length_m=path,
        extra_time_s=extra,
        mean_speed_mps=speed,
        extra_distance_m=extra_m,
        steps=steps,
    )


AGGREGATED = ("success_rate", "collision_rate", "timeout_rate", "robot_success_rate", "time_spent_s",
              "path_length_m", "extra_time_s", "mean_speed_mps", "extra_distance_m")


def aggregate(episodes: list[EpisodeMetrics]) -> dict:
    """Mean and std over episodes; NaN entries (e.g. time of failed episodes) are left out."""
    if not episodes:
        raise ValueError("no episodes to aggregate")
    cols = {k: np.array([asdict(e)[k if k != "success_rate" else "success"] for e in episodes], float) for k in AGGREGATED}
    out: dict = {"episodes": len(episodes), "n_robots": episodes[0].n_robots}
    for k, v in cols.items():
        finite = v[np.isfinite(v)]
        out[k] = float(finite.mean()) if finite.size else float("nan")
        out[k + "_std"] = float(finite.std()) if finite.size else float("nan")
    return out
