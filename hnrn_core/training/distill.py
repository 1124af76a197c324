"""Start `hnrn`'s memory actor from ORCA's crossings: DAgger inside the fused policy.

Why. A collision-avoidance actor trained from a random start with DDPG first learns to brake,
the one answer that is never punished; eq 9 then adds that brake to the target's pull and
robots stall face to face. ORCA, which sees every neighbour's true position and velocity,
crosses a crowd at nearly the straight-line time by a shared convention (every robot turns
the same way). The actor cannot see what ORCA sees, but three laser frames show the
neighbours' motion, so it can learn the same convention from the scans. CADRL (Chen et al.
2017) starts its value network from ORCA's trajectories for the same reason.

What is learned is the actor's part of eq 9. At each step the label is the correction that
makes the fused command equal ORCA's command u*:

    a* = clip((u* - v_target) / (lambda2 * lambda_s), -1, 1)

with the lambda_s the HMM gives at that step (after the clear approach), and the squared error is
weighted by (lambda2 * lambda_s)^2, i.e. measured on the fused command. Where lambda_s is low the
actor has little authority and its error matters little; where the HMM calls the scan
cluttered, the fused command follows the actor.

DAgger (Ross et al. 2011): the first round is driven by ORCA; in each later round a share of
the robots (`expert_share`) is driven by ORCA and the others by the fused policy with the actor
fitted so far, and every robot's state is labelled with ORCA's command. The data set grows with
every round, so the actor learns to recover from the states its own mistakes lead to, which
plain imitation never shows it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from hnrn_core.policies.actor_memory import HISTORY, MEMORY_DIM
from hnrn_core.policies.numpy_actor import ACTOR_BEAMS, NumpyActor
from hnrn_core.policies.orca import make_orca_tuned
from hnrn_core.policies.base import to_cmd_vel
from hnrn_core.rollout import observe
from hnrn_core.world import World

V_TARGET_COLUMNS = slice(ACTOR_BEAMS * HISTORY, ACTOR_BEAMS * HISTORY + 2)


@dataclass
class DistillConfig:
    rounds: int = 5
    """DAgger rounds (the first driven by ORCA alone)."""
    episodes: int = 40
    """Roll-outs per round, over the training mix in turn."""
    max_steps: int = 300
    """Step cap of a roll-out (30 s)."""
    expert_share: tuple[float, ...] = (1.0, 0.5, 0.3, 0.15, 0.0)
    """Share of the robots ORCA drives in each round (the last value repeats)."""
    fit_updates: int = 4000
    """Regression steps after each round (batch `batch_size`, Adam `lr`), from the last fit."""
    batch_size: int = 512
    lr: float = 1e-3
    row_stride: int = 1
    """Keep every k-th step's rows (1 = all)."""


@dataclass
class DistillFit:
    rows: int
    episodes: int
    mse: float
    """Weighted squared error of the fitted actor on the fused command, over all rows."""
    rounds: list[dict] = field(default_factory=list)


def orca_labels(u_expert: np.ndarray, v_target: np.ndarray, hazard: np.ndarray, lambda2: float) -> tuple[np.ndarray, np.ndarray]:
    """(labels (N, 2) in [-1, 1], weights (N,)): the actor output that makes eq 9 give u_expert,
    clipped, and the squared authority (lambda2 * lambda_s)^2 of the actor on the fused command."""
    k = lambda2 * np.asarray(hazard, float).reshape(-1, 1)
    labels = np.clip((np.asarray(u_expert, float) - np.asarray(v_target, float)) / k, -1.0, 1.0)
    return labels.astype(np.float32), (k[:, 0] ** 2).astype(np.float32)


def collect_round(make_student, expert_share: float, scenario_of, episodes: int, max_steps: int, seed: int,
                  row_stride: int = 1) -> tuple[list, list, list]:
    """One DAgger round: roll-outs with a share of the robots driven by ORCA, every active robot's
    actor input labelled with ORCA's command. Returns lists of (x, label, weight) arrays."""
    xs, ys, ws = [], [], []
    rng = np.random.default_rng(seed)
    for e in range(episodes):
        world = World(scenario_of(e, seed + e))
        student = make_student()
        expert = make_orca_tuned(world.config)
        n = world.n_robots
        student.reset(n, seed + e)
        expert.reset(n, seed + e)
        expert.set_scenario(world.scenario)
        by_expert = rng.random(n) < expert_share
        for t in range(max_steps):
            if world.all_done:
                break
            obs = observe(world)
            action = student.act(obs)
            u = expert.act(obs)
            if t % row_stride == 0:
                a = obs.active
                x = student.last_actor_input
                y, w = orca_labels(u, x[:, V_TARGET_COLUMNS], student.last_hazard, student.lambda2)
                xs.append(x[a])
                ys.append(y[a])
                ws.append(w[a])
            action = np.where(by_expert[:, None], u, action)
            cmd = to_cmd_vel(action, world.config)
            cmd[~obs.active] = 0.0
            world.step(cmd)
    return xs, ys, ws


def fit_weighted(actor: torch.nn.Module, x: np.ndarray, y: np.ndarray, w: np.ndarray, updates: int, seed: int,
                 lr: float, batch_size: int) -> float:
    """Weighted MSE regression of `actor` onto (x, y); the weighted error over all rows after."""
    g = torch.Generator().manual_seed(seed)
    xt, yt, wt = torch.as_tensor(x), torch.as_tensor(y), torch.as_tensor(w)
    opt = torch.optim.Adam(actor.parameters(), lr=lr)
    for _ in range(int(updates)):
        idx = torch.randint(0, len(xt), (batch_size,), generator=g)
        loss = (wt[idx, None] * (actor(xt[idx]) - yt[idx]) ** 2).sum(1).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        err = 0.0
        for i in range(0, len(xt), 65536):
            sl = slice(i, i + 65536)
            err += float((wt[sl, None] * (actor(xt[sl]) - yt[sl]) ** 2).sum())
        return err / len(xt)


def distill(agent, make_student_for, scenario_of, cfg: DistillConfig, seed: int, progress=None) -> DistillFit:
    """DAgger of ORCA into `agent.actor` (a DDPG agent whose actor takes MEMORY_DIM inputs).
    `make_student_for(actor)` builds the fused policy around a NumpyActor; `scenario_of(e, seed)`
    gives the e-th roll-out's scenario. The fitted actor becomes the target actor and the anchor."""
    if agent.obs_dim != MEMORY_DIM:
        raise ValueError(f"distillation needs a memory actor ({MEMORY_DIM} inputs), got {agent.obs_dim}")
    xs, ys, ws = [], [], []
    fit = DistillFit(rows=0, episodes=0, mse=float("nan"))
    for r in range(cfg.rounds):
        share = cfg.expert_share[min(r, len(cfg.expert_share) - 1)]
        params = agent.actor_params()
        x, y, w = collect_round(lambda: make_student_for(NumpyActor.from_params(params)), share, scenario_of,
                                cfg.episodes, cfg.max_steps, seed + 1000 * r, cfg.row_stride)
        xs += x
        ys += y
        ws += w
        X, Y, W = np.concatenate(xs), np.concatenate(ys), np.concatenate(ws)
        mse = fit_weighted(agent.actor, X, Y, W, cfg.fit_updates, seed + r, cfg.lr, cfg.batch_size)
        fit.rounds.append({"round": r, "expert_share": share, "rows": int(len(X)), "mse": mse})
        fit.rows, fit.episodes, fit.mse = int(len(X)), fit.episodes + cfg.episodes, mse
        if progress is not None:
            progress(fit.rounds[-1])
    agent.actor_target.load_state_dict(agent.actor.state_dict())
    agent.set_anchor()
    return fit
