"""Target-aware DDPG actors (Fig 4 regimes (a), (b)): the same MLP as HNRN's collision actor,
but its input also carries the target and the robot's own velocity, and it alone drives the
robot (no target controller, no hazard fusion). Two trained variants ship:
- `two-stage` (two_stage.npz): first trained obstacle-free with a target, then in the
  multi-robot world (`hnrn train two-stage` / `hnrn train ddpg --regime two-stage`);
- `ddpg-hybrid` (ddpg_hybrid.npz): trained directly in the multi-robot world with the hybrid
  reward (`hnrn train ddpg --regime hybrid`), end-to-end DDPG.

Input (65): `actor_input(scan)` (60 sectors / max range) + `target_features` (distance / 6 m,
cos, sin of the target bearing, v / v_max, w / w_max). numpy only: no torch import.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hnrn_core.policies.base import ActorPolicy, Observation
from hnrn_core.policies.e2e_rl import TARGET_FEATURES, target_features
from hnrn_core.policies.numpy_actor import ACTOR_BEAMS, NumpyActor, actor_input

WEIGHTS_DIR = Path(__file__).resolve().parent.parent / "weights"
INPUT_DIM = ACTOR_BEAMS + TARGET_FEATURES


def target_aware_input(obs: Observation) -> np.ndarray:
    """(N, 65) float32: the HNRN actor's scan input followed by the target features."""
    return np.concatenate([actor_input(obs.scan, obs.range_max_m), target_features(obs.pose, obs.goal, obs.velocity)], axis=1)


class TargetAwarePolicy(ActorPolicy):
    """The actor's action is the command; Gaussian exploration noise when training. Same
    training hooks as HNRNPolicy (`ActorPolicy`)."""

    def __init__(self, actor: NumpyActor, exploration_noise: float = 0.0, seed: int = 0, name: str = "two-stage"):
        self.name = name
        self.actor = actor
        self.exploration_noise = float(exploration_noise)
        self.actor_version = 0
        self.reset(1, seed)

    def reset(self, n_robots: int, seed: int = 0) -> None:
        self.rng = np.random.default_rng(seed)
        self.last_actor_input = None
        self.last_collision_action = np.zeros((n_robots, 2))

    def act(self, obs: Observation) -> np.ndarray:
        x = target_aware_input(obs)
        self.last_actor_input = x
        a = self.actor(x)
        if self.exploration_noise > 0:
            a = np.clip(a + self.rng.normal(0.0, self.exploration_noise, a.shape), -1.0, 1.0)
        self.last_collision_action = a
        return a


def _load(weights_dir, file: str, name: str, command: str) -> NumpyActor:
    from hnrn_core.errors import UserError

    path = Path(weights_dir or WEIGHTS_DIR) / file
    if not path.exists():
        from hnrn_core.errors import MissingWeights

        raise MissingWeights(f"{name} weights {path} not found: run `{command}` or pass weights_dir")
    actor = NumpyActor.from_npz(path)
    if actor.input_dim != INPUT_DIM:
        raise UserError(f"{path} is an actor with {actor.input_dim} inputs, {name} needs {INPUT_DIM} (scan + target)")
    return actor


def make_two_stage(weights_dir=None, exploration_noise: float = 0.0, seed: int = 0) -> TargetAwarePolicy:
    return TargetAwarePolicy(_load(weights_dir, "two_stage.npz", "two-stage", "hnrn train two-stage"), exploration_noise, seed, "two-stage")


def make_ddpg_hybrid(weights_dir=None, exploration_noise: float = 0.0, seed: int = 0) -> TargetAwarePolicy:
    return TargetAwarePolicy(_load(weights_dir, "ddpg_hybrid.npz", "ddpg-hybrid", "hnrn train ddpg --regime hybrid"),
                             exploration_noise, seed, "ddpg-hybrid")
