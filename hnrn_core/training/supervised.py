"""Supervised baseline training: roll out an ORCA teacher, record (features, command), fit an MLP.

Behaviour cloning only (no DAgger): the student sees the states the teacher visits, which is
what the paper describes ("training data comes from ORCA") and why it degrades in crowds.
torch is imported inside `fit_mlp` only; the result is plain arrays for `NumpyActor`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from hnrn_core.policies.supervised import supervised_features
from hnrn_core.rollout import run_episode
from hnrn_core.scenarios import make_scenario
from hnrn_core.world import World

DEMO_SEED_OFFSET = 10_000
"""Demonstration episodes use seeds 10000 + ...: never the evaluation seeds 0..E-1."""


@dataclass
class Demonstrations:
    features: np.ndarray  # (M, D) float32
    actions: np.ndarray  # (M, 2) float32, the teacher's normalized (v_x, v_z)
    episodes: int
    teacher_success_rate: float


def collect_demonstrations(teacher, scenarios: list[str], episodes: int, seed: int, max_steps: int = 400,
                           progress=None) -> Demonstrations:
    """One (features, action) row per active robot per step, from `episodes` roll-outs per scenario."""
    feats, acts, successes = [], [], []
    for k, name in enumerate(scenarios):
        for e in range(episodes):
            s = DEMO_SEED_OFFSET + 1000 * seed + 100 * k + e
            world = World(make_scenario(name, s))

            def on_step(w, obs, cmd):
                rows = np.flatnonzero(obs.active)
                feats.append(supervised_features(obs, w.config)[rows])
                scale = np.array([w.config.v_max_mps, w.config.w_max_rps])
                acts.append((cmd[rows] / scale).astype(np.float32))

            res = run_episode(world, teacher, seed=s, max_steps=max_steps, on_step=on_step)
            successes.append(res.metrics.success)
            if progress is not None:
                progress.update(1)
    return Demonstrations(np.concatenate(feats), np.concatenate(acts), len(successes), float(np.mean(successes)))


@dataclass(frozen=True)
class FitConfig:
    hidden: tuple[int, ...] = (128, 128)
    """Hidden layer widths (ReLU), tanh output: the NumpyActor layout."""
    lr: float = 1e-3
    batch: int = 512
    epochs: int = 30
    val_fraction: float = 0.1
    weight_decay: float = 1e-5


def fit_mlp(demos: Demonstrations, config: FitConfig, seed: int,
            on_epoch: Callable[[int, int, float, float, dict], None] | None = None,
            progress=None) -> dict[str, np.ndarray]:
    """MSE regression of the teacher's actions; returns params w0, b0, ... (nn.Linear layout).

    `on_epoch(epoch, updates, train_loss, val_loss, params)` is called after every epoch.
    """
    import torch
    from torch import nn

    # One thread: on this shared 2-core machine two OpenMP threads spin against the other
    # jobs and a minibatch took 200 ms instead of 6 ms (measured).
    torch.set_num_threads(1)
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    x = torch.from_numpy(np.ascontiguousarray(demos.features, dtype=np.float32))
    y = torch.from_numpy(np.ascontiguousarray(demos.actions, dtype=np.float32))
    order = rng.permutation(len(x))
    n_val = max(1, int(len(x) * config.val_fraction))
    val, train = order[:n_val], order[n_val:]
    dims = (x.shape[1], *config.hidden, 2)
    layers: list[nn.Module] = []
    for i in range(len(dims) - 1):
        layers.append(nn.Linear(dims[i], dims[i + 1]))
        layers.append(nn.ReLU() if i < len(dims) - 2 else nn.Tanh())
    net = nn.Sequential(*layers)
    opt = torch.optim.Adam(net.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    updates = 0
    for epoch in range(config.epochs):
        net.train()
        perm = torch.from_numpy(rng.permutation(train))
        total = 0.0
        for start in range(0, len(perm), config.batch):
            idx = perm[start:start + config.batch]
            loss = nn.functional.mse_loss(net(x[idx]), y[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item() * len(idx)
            updates += 1
        net.eval()
        with torch.no_grad():
            val_loss = float(nn.functional.mse_loss(net(x[val]), y[val]))
        if on_epoch is not None:
            on_epoch(epoch, updates, total / len(train), val_loss, export_params(net))
        if progress is not None:
            progress.update(1)
            progress.set_postfix(train=f"{total / len(train):.4f}", val=f"{val_loss:.4f}")
    return export_params(net)


def export_params(net) -> dict[str, np.ndarray]:
    """nn.Sequential of Linear layers -> {"w0", "b0", ...} float32 arrays (out, in)."""
    from torch import nn

    linear = [m for m in net if isinstance(m, nn.Linear)]
    out: dict[str, np.ndarray] = {}
    for i, m in enumerate(linear):
        out[f"w{i}"] = m.weight.detach().cpu().numpy().astype(np.float32)
        out[f"b{i}"] = m.bias.detach().cpu().numpy().astype(np.float32)
    return out
