"""Replay buffer that keeps `terminated` (collision: no bootstrap) and `truncated` (episode cap,
arrival: bootstrap) apart all the way to the DDPG target, as stable-baselines3 does."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class Batch(NamedTuple):
    obs: np.ndarray  # (B, D) float32
    action: np.ndarray  # (B, A)
    reward: np.ndarray  # (B,)
    next_obs: np.ndarray  # (B, D)
    terminated: np.ndarray  # (B,) float32 1.0 = the state after has no value
    truncated: np.ndarray  # (B,) float32 1.0 = cut by the cap, the state after still has value


class ReplayBuffer:
    """Fixed-size ring of rows; `add` takes many rows at once (all robots of a step)."""

    def __init__(self, obs_dim: int, action_dim: int, capacity: int):
        self.capacity = int(capacity)
        self.obs = np.zeros((capacity, obs_dim), np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), np.float32)
        self.action = np.zeros((capacity, action_dim), np.float32)
        self.reward = np.zeros(capacity, np.float32)
        self.terminated = np.zeros(capacity, np.float32)
        self.truncated = np.zeros(capacity, np.float32)
        self.pos = 0
        self.size = 0
        self.added = 0
        """Rows ever added (a checkpoint keeps this count, not the rows)."""

    def __len__(self) -> int:
        return self.size

    def add(self, obs, action, reward, next_obs, terminated, truncated) -> None:
        obs = np.asarray(obs, np.float32).reshape(-1, self.obs.shape[1])
        n = obs.shape[0]
        cols = dict(
            obs=obs,
            action=np.asarray(action, np.float32).reshape(n, self.action.shape[1]),
            reward=np.asarray(reward, np.float32).reshape(n),
            next_obs=np.asarray(next_obs, np.float32).reshape(n, self.obs.shape[1]),
            terminated=np.asarray(terminated, np.float32).reshape(n),
            truncated=np.asarray(truncated, np.float32).reshape(n),
        )
        for k, v in cols.items():
            if not np.all(np.isfinite(v)):
                raise ValueError(f"experience column {k} contains NaN or infinite values")
        idx = (self.pos + np.arange(n)) % self.capacity
        for k, v in cols.items():
            getattr(self, k)[idx] = v
        self.pos = int((self.pos + n) % self.capacity)
        self.size = int(min(self.capacity, self.size + n))
        self.added += n

    def sample(self, batch_size: int, rng: np.random.Generator) -> Batch:
        idx = rng.integers(0, self.size, batch_size)
        return Batch(self.obs[idx], self.action[idx], self.reward[idx], self.next_obs[idx],
                     self.terminated[idx], self.truncated[idx])
