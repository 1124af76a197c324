"""Roll-outs that gather per-robot laser sequences (for the HMM) through the one roll-out loop."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hnrn_core.policies.base import Observation, PolicyBase
from hnrn_core.policies.hazard import hazard_features
from hnrn_core.policies.target import target_velocity
from hnrn_core.rollout import run_episode
from hnrn_core.scenarios import make_scenario
from hnrn_core.training.rewards import coverage_reward
from hnrn_core.world import World


class NoisyTargetPolicy(PolicyBase):
    """The simple data-collection policy: the target controller plus Gaussian noise, so that
    robots meet each other head-on, swerve, brush walls and crash: every degree of clutter."""

    name = "noisy-target"

    def __init__(self, noise: float = 0.3):
        self.noise = noise

    def reset(self, n_robots: int, seed: int = 0) -> None:
        self.rng = np.random.default_rng(seed)

    def act(self, obs: Observation) -> np.ndarray:
        a = target_velocity(obs.pose, obs.goal)
        return np.clip(a + self.rng.normal(0, self.noise, a.shape), -1, 1)


@dataclass
class ScanSequences:
    features: np.ndarray  # (T, F) stacked sequences, hmmlearn layout
    lengths: np.ndarray  # (S,) rows per sequence
    coverage: np.ndarray  # (T,) eq 5 of each row's scan, as the HMM sees it (clipped at range_m)


def collect_sequences(scenarios: list[str], episodes: int, seed: int, policy=None, max_steps: int = 300,
                      progress=None, range_m: float | None = None) -> ScanSequences:
    """`episodes` per scenario; one sequence per robot per episode, its scans while active.
    `range_m` clips the scans as the HMM will see them (features and eq-5 coverage alike: eq 5's
    L_max is then the clipped range)."""
    policy = policy or NoisyTargetPolicy()
    feats, lengths, cover = [], [], []
    k = 0
    for name in scenarios:
        for e in range(episodes):
            s = seed + 1000 * k + e
            world = World(make_scenario(name, s))
            rows: list[list] = [[] for _ in range(world.n_robots)]
            rcov: list[list] = [[] for _ in range(world.n_robots)]

            def on_step(w, obs, cmd, rows=rows, rcov=rcov):
                f = hazard_features(obs.scan, obs.range_max_m, range_m=range_m)
                c = coverage_reward(obs.scan, obs.range_max_m, range_m)
                for i in np.flatnonzero(obs.active):
                    rows[i].append(f[i])
                    rcov[i].append(c[i])

            run_episode(world, policy, seed=s, max_steps=max_steps, on_step=on_step)
            for r, c in zip(rows, rcov):
                if len(r) >= 2:
                    feats.append(np.array(r))
                    cover.append(np.array(c))
                    lengths.append(len(r))
            if progress is not None:
                progress.update(1)
        k += 1
    return ScanSequences(np.concatenate(feats), np.array(lengths), np.concatenate(cover))
