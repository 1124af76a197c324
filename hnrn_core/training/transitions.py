"""What a training transition is, wherever it is made: the seeds, the exploration noise and the
reward. Both samplers (hnrn_core/training/samplers.py in-process, services/fleet_sampler.py
across agent processes) take them from here, so that with the same seed they produce the same
rows: an agent process, which has one robot, and the in-process sampler, which has a whole
world in one array, draw each robot's noise from the same generator and compute its reward by
the same function on the same float64 values.

Numpy only: an agent process imports this module (no torch).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import NamedTuple

import numpy as np

from hnrn_core.training.rewards import COLLISION_PENALTY, REWARD_RANGE_M

class Transition(NamedTuple):
    """Rows of experience: one robot's step, or many stacked (a world's step, an agent's batch,
    a replay sample). As in stable-baselines3's buffers, `terminated` (nothing after it has value:
    a collision) is kept apart from `truncated` (cut by the episode cap or an arrival: the state
    after still has value, the target bootstraps)."""

    obs: np.ndarray
    """(R, D) the actor's input (with the critic's extra columns when the critic sees more)."""
    action: np.ndarray
    """(R, A) the action taken, exploration noise included."""
    reward: np.ndarray
    """(R,)"""
    next_obs: np.ndarray
    """(R, D) the input at the next step."""
    terminated: np.ndarray
    """(R,) 1 / True: no bootstrap."""
    truncated: np.ndarray
    """(R,) 1 / True: the episode was cut here, bootstrap."""


TRAIN_SEED_BASE = 1_000_000
"""Training episodes use scenario seeds from here on: the evaluations use 0-99 (the final table)
and 10 000 + e (the periodic evaluation), so no training layout is ever evaluated on."""

WORLD_SEED_STRIDE = 10007
"""World j of a run uses seeds base + j * stride + e (e = its episode index); the launcher's
world services number their episodes the same way."""


def robot_seed(seed: int, index: int) -> int:
    """Each robot's generator comes from its episode's seed and its index."""
    return int(np.random.SeedSequence([int(seed), int(index)]).generate_state(1)[0])


def episode_seed(base: int, world: int, episode: int) -> int:
    """The scenario seed of world `world`'s `episode`-th episode."""
    return int(base) + int(world) * WORLD_SEED_STRIDE + int(episode)


def train_seed_base(seed: int) -> int:
    """The first training scenario seed of a run with `seed`."""
    return TRAIN_SEED_BASE + 100_000 * int(seed)


class PerRobotNoise:
    """Exploration noise with one generator per robot, seeded `robot_seed(seed, i)`, drawn only
    for the robots that act this step (`active`); AR(1) with correlation `rho` per robot.

    A policy that steps a whole world draws its noise from one generator for all robots; an
    agent process has one robot and its own generator. Installed as the policy's `_exploration`
    (`install`), this makes the in-process draws the ones the agents make, robot by robot."""

    def __init__(self, n_robots: int, seed: int, rho: float = 0.0):
        self.rngs = [np.random.default_rng(robot_seed(seed, i)) for i in range(int(n_robots))]
        self.rho = float(rho)
        self.std = 0.0
        self.active = np.ones(int(n_robots), bool)
        self.state: list[np.ndarray | None] = [None] * int(n_robots)

    def __call__(self, shape) -> np.ndarray:
        out = np.zeros(shape)
        rho = self.rho
        for i in np.flatnonzero(self.active):
            e = self.rngs[i].normal(0.0, self.std, (1, shape[1]))
            if rho != 0.0:
                prev = self.state[i]
                e = e if prev is None else rho * prev + np.sqrt(1.0 - rho * rho) * e
                self.state[i] = e
            out[i] = e[0]
        return out

    def install(self, policy) -> None:
        """Make `policy` (an HNRNPolicy) draw its exploration noise here; `std` follows the
        policy's `exploration_noise` at every draw."""
        def draw(shape, _policy=policy):
            self.std = _policy.exploration_noise
            return self(shape)

        policy._exploration = draw


@dataclass(frozen=True)
class RewardSpec:
    """The reward of a training run and what ends a robot's episode, as both samplers apply it.

    variant 'memory' / 'plus': progress + arrival + collision (`HybridReward` with this collision
    penalty for 'memory', its own for 'plus'); arrival and collision are terminal. variant 'hnrn':
    the paper's collision-only reward (eq-5 coverage on the scan clipped at `reward_range_m`,
    plus the penalty); only a collision is terminal, and only when `collision_terminal`.
    Whatever ends a robot's episode without being terminal (arrival under 'hnrn', the cap, the
    world's last step) is truncated."""

    variant: str = "memory"
    collision_penalty: float = COLLISION_PENALTY
    reward_range_m: float | None = REWARD_RANGE_M
    collision_terminal: bool = True
    episode_steps: int | None = 30
    """A robot's episode is cut (truncated, bootstrapped) at every multiple of this many steps of
    its world (None: only at the world's last step)."""

    def __call__(self, d_prev, d_now, arrived, collided, w_rps, scans, range_max_m) -> tuple[np.ndarray, np.ndarray]:
        """(reward, terminated), one per robot, from float64 arrays of the step: the distance to
        the target before and after it, arrival and collision on it, the turn rate after it and
        the scans after it."""
        from dataclasses import replace

        from hnrn_core.training.hybrid_reward import HybridReward
        from hnrn_core.training.rewards import collision_reward

        arrived = np.asarray(arrived, bool)
        collided = np.asarray(collided, bool)
        if self.variant in ("memory", "plus"):
            hybrid = HybridReward() if self.variant == "plus" else replace(HybridReward(), collision=float(self.collision_penalty))
            return hybrid(d_prev, d_now, arrived, collided, w_rps), collided | arrived
        r = collision_reward(scans, collided, range_max_m, self.reward_range_m, self.collision_penalty)
        return r, (collided if self.collision_terminal else np.zeros_like(collided))

    def as_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "RewardSpec":
        unknown = set(d) - set(cls.__dataclass_fields__)
        if unknown:
            raise ValueError(f"unknown reward fields {sorted(unknown)}")
        return cls(**d)


def actor_variant(input_dim: int) -> str:
    """The training variant whose actor takes `input_dim` inputs ('memory' or 'hnrn')."""
    from hnrn_core.policies.actor_memory import MEMORY_DIM
    from hnrn_core.policies.numpy_actor import ACTOR_BEAMS

    variants = {MEMORY_DIM: "memory", ACTOR_BEAMS: "hnrn"}
    if int(input_dim) not in variants:
        raise ValueError(f"an actor of {input_dim} inputs is neither the memory actor ({MEMORY_DIM}) "
                         f"nor the paper's ({ACTOR_BEAMS})")
    return variants[int(input_dim)]


def goal_distance(pose: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """(N,) distance of each robot (pose rows x, y, ...) to its target, as both samplers compute it."""
    pose = np.asarray(pose, np.float64).reshape(-1, 3)
    goal = np.asarray(goal, np.float64).reshape(-1, 2)
    return np.hypot(goal[:, 0] - pose[:, 0], goal[:, 1] - pose[:, 1])


def noise_at(start: float, final: float, updates: int, total_updates: int) -> float:
    """The exploration noise std after `updates` of `total_updates` (linear decay)."""
    frac = min(1.0, int(updates) / max(1, int(total_updates)))
    return float(start) + (float(final) - float(start)) * frac
