"""Start the DDPG actor from a scripted avoidance (`hnrn train ddpg --prior corridor|turn-and-drive`).

Why: trained from a random actor with the collision-only reward, DDPG first learns to brake
(always safe), and eq 9 then makes robots stall face to face; in every such run the robot
arrival rate peaked early and drifted down. Starting the actor from an avoidance with a sense of
rotation (`hnrn_core.policies.scripted.AVOIDANCES`: the shipped actor started from
`CorridorAvoidance`, an earlier one from `TurnAndDrive`) puts DDPG where eq 9 works, and the
paper's reward then tunes it (less caution where there is room, more where there is not).

The imitation is plain regression: roll out the scripted HNRN policy (with correlated noise, so
the data also covers the states a learning actor drifts into) over the training mix, label
every active robot's actor input with the scripted action, and fit the actor by MSE. The actor
sees the 60-sector min-pooled scan; the labels come from the full scan.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from hnrn_core.policies.hazard import HazardModel
from hnrn_core.policies.numpy_actor import actor_input
from hnrn_core.policies.scripted import ScriptedHNRNPolicy, scripted_avoidance
from hnrn_core.rollout import run_episode
from hnrn_core.training.training_scenarios import training_scenario
from hnrn_core.world import World


@dataclass
class PriorFit:
    rows: int
    episodes: int
    mse: float
    """Mean squared error of the fitted actor on all rows, against the clipped labels."""


def collect_prior_rows(prior: str, hazard: HazardModel, scenario_mix, episodes: int, seed: int,
                       noise: float = 0.3, noise_correlation: float = 0.9,
                       max_steps: int = 300) -> tuple[np.ndarray, np.ndarray]:
    """(actor inputs (R, 60) float32, scripted actions clipped to [-1, 1] (R, 2) float32)."""
    policy = ScriptedHNRNPolicy(hazard, scripted_avoidance(prior), exploration_noise=noise, noise_correlation=noise_correlation)
    xs, ys = [], []

    def grab(world, obs, cmd):  # after policy.act(obs): its noiseless avoidance is the label
        a = obs.active
        xs.append(actor_input(obs.scan[a], obs.range_max_m))
        ys.append(policy.last_avoidance[a])

    for e in range(episodes):
        name = scenario_mix[e % len(scenario_mix)]
        world = World(training_scenario(name, seed + e))
        run_episode(world, policy, seed=seed + e, max_steps=max_steps, on_step=grab)
    return np.concatenate(xs), np.clip(np.concatenate(ys), -1.0, 1.0).astype(np.float32)


def fit_actor(actor: torch.nn.Module, x: np.ndarray, y: np.ndarray, updates: int, seed: int,
              lr: float = 1e-3, batch_size: int = 512) -> float:
    """Regress `actor` onto (x, y) by MSE with Adam; returns the MSE over all rows after."""
    g = torch.Generator().manual_seed(seed)
    xt, yt = torch.as_tensor(x), torch.as_tensor(y)
    opt = torch.optim.Adam(actor.parameters(), lr=lr)
    for _ in range(int(updates)):
        idx = torch.randint(0, len(xt), (batch_size,), generator=g)
        loss = ((actor(xt[idx]) - yt[idx]) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        return float(((actor(xt) - yt) ** 2).mean())


def start_from_prior(agent, prior: str, hazard: HazardModel, scenario_mix, episodes: int, updates: int,
                     seed: int) -> PriorFit:
    """Fit the DDPG agent's actor to the prior, copy it into the target actor, and make it the
    anchor of DDPGConfig.anchor_weight."""
    x, y = collect_prior_rows(prior, hazard, scenario_mix, episodes, seed)
    mse = fit_actor(agent.actor, x, y, updates, seed)
    agent.actor_target.load_state_dict(agent.actor.state_dict())
    agent.set_anchor()
    return PriorFit(rows=len(x), episodes=episodes, mse=mse)
