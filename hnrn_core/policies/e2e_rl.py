"""End-to-end RL baseline (Long et al. 2018 style): one network maps laser history +
target + own velocity straight to (v_x, v_z). Trained with PPO (`hnrn train e2e-rl`,
`hnrn_core/training/e2e_rl.py`); evaluated here with numpy only (no torch import), through the
same MLP evaluator as the HNRN actor (`NumpyActor`), using the Gaussian policy's mean.

The input of one robot is, concatenated:
- the last `history` laser frames, each `actor_input(scan)` (60 min-pooled sectors / max range),
  newest first; at the first step of an episode the first frame is repeated;
- `target_features`: distance to the target / `distance_scale_m`, cos and sin of its bearing in
  the robot frame, and the robot's own (v / v_max, w / w_max).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from hnrn_core.config import WorldConfig
from hnrn_core.errors import MissingWeights, UserError
from hnrn_core.geometry import wrap_angle
from hnrn_core.policies.base import Observation, PolicyBase
from hnrn_core.policies.actor_memory import ScanHistory
from hnrn_core.policies.numpy_actor import ACTOR_BEAMS, NumpyActor, actor_input

WEIGHTS_DIR = Path(__file__).resolve().parent.parent / "weights"
WEIGHTS_FILE = "e2e_rl.npz"
TARGET_FEATURES = 5


@dataclass(frozen=True)
class E2EInputConfig:
    beams: int = ACTOR_BEAMS
    """Sectors per laser frame (min-pooled, as the HNRN actor's input)."""
    history: int = 3
    """Laser frames stacked (Long et al. use 3)."""
    distance_scale_m: float = 6.0
    """Target distance is divided by this (half the arena side) to be O(1)."""

    @property
    def dim(self) -> int:
        return self.beams * self.history + TARGET_FEATURES


def target_features(pose, goal, velocity, distance_scale_m: float = 6.0, config: WorldConfig | None = None) -> np.ndarray:
    """(N, 5) float32: d / scale, cos(bearing), sin(bearing), v / v_max, w / w_max."""
    cfg = config or WorldConfig()
    pose = np.asarray(pose, dtype=np.float64).reshape(-1, 3)
    goal = np.asarray(goal, dtype=np.float64).reshape(-1, 2)
    vel = np.asarray(velocity, dtype=np.float64).reshape(-1, 2)
    dx, dy = goal[:, 0] - pose[:, 0], goal[:, 1] - pose[:, 1]
    bearing = wrap_angle(np.arctan2(dy, dx) - pose[:, 2])
    return np.stack([np.hypot(dx, dy) / distance_scale_m, np.cos(bearing), np.sin(bearing),
                     vel[:, 0] / cfg.v_max_mps, vel[:, 1] / cfg.w_max_rps], axis=1).astype(np.float32)


class E2EInput:
    """Per-robot laser history: `reset(n)` clears it, each call pushes one frame per robot."""

    def __init__(self, config: E2EInputConfig | None = None, n_robots: int = 0):
        self.config = config or E2EInputConfig()
        self.reset(n_robots)

    def reset(self, n_robots: int) -> None:
        self._history = ScanHistory(self.config.history)
        self._n = int(n_robots)

    def __call__(self, obs: Observation) -> np.ndarray:
        cfg = self.config
        stack = self._history.push(actor_input(obs.scan, obs.range_max_m, cfg.beams))
        tf = target_features(obs.pose, obs.goal, obs.velocity, cfg.distance_scale_m)
        return np.concatenate([stack, tf], axis=1)


def save_weights(path, params: dict[str, np.ndarray], input_config: E2EInputConfig, meta: dict | None = None) -> None:
    """npz of the mean network (w0, b0, ... as NumpyActor), log_std, and the input config."""
    extra = {"input_config": np.array(json.dumps(asdict(input_config))), "meta": np.array(json.dumps(meta or {}))}
    np.savez(path, **{k: np.asarray(v, dtype=np.float32) for k, v in params.items()}, **extra)


def load_weights(path) -> tuple[dict[str, np.ndarray], E2EInputConfig, dict]:
    path = Path(path)
    if not path.exists():
        raise MissingWeights(f"e2e-rl weights {path} not found: run `hnrn train e2e-rl` or pass weights_dir")
    with np.load(path) as data:
        params = {k: data[k] for k in data.files if k not in ("input_config", "meta")}
        cfg = E2EInputConfig(**json.loads(str(data["input_config"])))
        meta = json.loads(str(data["meta"])) if "meta" in data.files else {}
    return params, cfg, meta


class E2EPolicy(PolicyBase):
    """The trained Gaussian policy, acting with its mean (deterministic) or sampling (`stochastic`)."""

    name = "e2e-rl"

    def __init__(self, params: dict[str, np.ndarray], input_config: E2EInputConfig, stochastic: bool = False, seed: int = 0):
        self.actor = NumpyActor.from_params({k: v for k, v in params.items() if k[0] in "wb" and k[1:].isdigit()})
        if self.actor.input_dim != input_config.dim:
            raise UserError(f"e2e-rl weights expect {self.actor.input_dim} inputs, the input config gives {input_config.dim}")
        self.log_std = np.asarray(params.get("log_std", np.full(2, -20.0)), dtype=np.float64)
        self.input = E2EInput(input_config)
        self.stochastic = stochastic
        self._rng = np.random.default_rng(seed)

    def reset(self, n_robots: int, seed: int = 0) -> None:
        self.input.reset(n_robots)
        self._rng = np.random.default_rng(seed)

    def act(self, obs: Observation) -> np.ndarray:
        mean = self.actor(self.input(obs))
        if self.stochastic:
            mean = mean + np.exp(self.log_std) * self._rng.standard_normal(mean.shape)
        return np.clip(mean, -1.0, 1.0)


def make_e2e_rl(weights_dir=None, weights_file: str = WEIGHTS_FILE, stochastic: bool = False, seed: int = 0) -> E2EPolicy:
    params, cfg, _ = load_weights(Path(weights_dir or WEIGHTS_DIR) / weights_file)
    return E2EPolicy(params, cfg, stochastic=stochastic, seed=seed)
