"""Replay buffer that keeps `terminated` (collision: no bootstrap) and `truncated` (episode cap,
arrival: bootstrap) apart all the way to the DDPG target, as stable-baselines3 does."""

from __future__ import annotations

import numpy as np

from hnrn_core.training.transitions import Transition


class ReplayBuffer:
    """Fixed-size ring of rows, float32; `add` takes many rows at once (all robots of a step)."""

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

    def add(self, rows: Transition) -> None:
        obs = np.asarray(rows.obs, np.float32).reshape(-1, self.obs.shape[1])
        n = obs.shape[0]
        cols = Transition(
            obs=obs,
            action=np.asarray(rows.action, np.float32).reshape(n, self.action.shape[1]),
            reward=np.asarray(rows.reward, np.float32).reshape(n),
            next_obs=np.asarray(rows.next_obs, np.float32).reshape(n, self.obs.shape[1]),
            terminated=np.asarray(rows.terminated, np.float32).reshape(n),
            truncated=np.asarray(rows.truncated, np.float32).reshape(n),
        )
        for k, v in zip(Transition._fields, cols):
            if not np.all(np.isfinite(v)):
                raise ValueError(f"experience column {k} contains NaN or infinite values")
        idx = (self.pos + np.arange(n)) % self.capacity
        for store, v in zip(self._columns(), cols):
            store[idx] = v
        self.pos = int((self.pos + n) % self.capacity)
        self.size = int(min(self.capacity, self.size + n))
        self.added += n

    def _columns(self) -> Transition:
        return Transition(self.obs, self.action, self.reward, self.next_obs, self.terminated, self.truncated)

    def sample(self, batch_size: int, rng: np.random.Generator) -> Transition:
        """`batch_size` rows drawn with replacement (float32 columns; flags as 0.0 / 1.0)."""
        idx = rng.integers(0, self.size, batch_size)
        return Transition(*(column[idx] for column in self._columns()))
