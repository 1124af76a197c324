"""Supervised baseline: a small MLP imitating ORCA's command from what a robot senses.

Input per robot: the actor's laser preprocessing (`numpy_actor.actor_input`, 60 min-pooled
sectors / max range), the target in the robot frame (distance / GOAL_SCALE_M clipped to 1,
cos and sin of the bearing) and the robot's own (v, w) normalized. Output: (v_x, v_z) in
[-1, 1] through tanh. Unlike ORCA it sees no neighbor state: only its laser, as in the paper.
numpy only (NumpyActor); the torch training lives in `hnrn_core/training/supervised.py`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hnrn_core.config import WorldConfig
from hnrn_core.errors import MissingWeights
from hnrn_core.geometry import wrap_angle
from hnrn_core.policies.base import Observation, PolicyBase
from hnrn_core.policies.numpy_actor import NumpyActor, actor_input

WEIGHTS_FILE = "supervised.npz"
GOAL_SCALE_M = 10.0
"""Target distances are divided by this and clipped to 1 (the arena diagonal is ~17 m, but
beyond 10 m only the bearing matters)."""
EXTRA_FEATURES = 5
"""goal distance, cos bearing, sin bearing, v / v_max, w / w_max."""


def supervised_features(obs: Observation, config: WorldConfig | None = None) -> np.ndarray:
    """(N, beams + 5) float32 network input for every robot of the batch."""
    cfg = config or WorldConfig()
    scan = actor_input(obs.scan, obs.range_max_m)
    d = obs.goal - obs.pose[:, :2]
    dist = np.hypot(d[:, 0], d[:, 1])
    bearing = wrap_angle(np.arctan2(d[:, 1], d[:, 0]) - obs.pose[:, 2])
    extra = np.stack([
        np.minimum(dist / GOAL_SCALE_M, 1.0),
        np.cos(bearing),
        np.sin(bearing),
        obs.velocity[:, 0] / cfg.v_max_mps,
        obs.velocity[:, 1] / cfg.w_max_rps,
    ], axis=1)
    return np.concatenate([scan, extra.astype(np.float32)], axis=1)


class SupervisedPolicy(PolicyBase):
    """One batched numpy forward pass for all robots per step."""

    name = "supervised"

    def __init__(self, net: NumpyActor, config: WorldConfig | None = None):
        self.net = net
        self.config = config or WorldConfig()

    def reset(self, n_robots: int, seed: int = 0) -> None:
        pass

    def act(self, obs: Observation) -> np.ndarray:
        return self.net(supervised_features(obs, self.config))


def default_weights_path() -> Path:
    return Path(__file__).resolve().parent.parent / "weights" / WEIGHTS_FILE


def make_supervised(weights: str | None = None, weights_dir: str | None = None,
                    world_config: WorldConfig | None = None, **_ignored) -> SupervisedPolicy:
    """Load `supervised.npz` (from `weights`, or `weights_dir`, or the shipped weights)."""
    path = Path(weights) if weights else (Path(weights_dir) / WEIGHTS_FILE if weights_dir else default_weights_path())
    if not path.exists():
        raise MissingWeights(f"supervised weights {path} not found: run `hnrn train supervised --seed 0` first")
    return SupervisedPolicy(NumpyActor.from_npz(path), world_config)
