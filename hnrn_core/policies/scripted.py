"""A scripted turn-and-drive avoidance, scan only: the prior the DDPG actor starts from.

Why it exists. eq 9 adds the avoidance to the target command, and an avoidance that only pushes
back (what a collision-only reward teaches first: braking is always safe) cancels the target
command in front of every neighbour, so robots stall face to face (random-20: 0.585 of robots
arrive with the collision-only DDPG actor trained from scratch). What lets eq 9 work is an
avoidance with a sense of rotation, like the right-hand traffic rule:
- something ahead or ahead-left within `turn_range_m`: turn right (clockwise), harder the nearer;
- something beside on the left (45-135 degrees) and nothing close ahead: drive on, so that the
  target command does not pull the robot back into what it is passing (and a little while
  turning away from something ahead-left);
- something within `brake_range_m` ahead: back off; behind: move forward.
Every robot turning the same way resolves head-on and crossing encounters without talking.

It is used (a) as the initial actor of `hnrn train ddpg --prior turn-and-drive` (imitated, then
trained further by DDPG with the paper's collision-only reward) and (b) as the ablation
`hnrn-scripted` (the hierarchy with this avoidance instead of a learned one). numpy only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hnrn_core.policies.base import Observation
from hnrn_core.policies.hazard import HazardModel
from hnrn_core.policies.hnrn import HNRNPolicy, load_hazard, pop_additions


@dataclass(frozen=True)
class TurnAndDrive:
    turn_range_m: float = 1.3
    """Obstacles nearer than this in the front-left sector start the right turn."""
    turn_ramp_m: float = 0.7
    """The turn grows from 0 at turn_range_m to full at turn_range_m - turn_ramp_m."""
    brake_range_m: float = 0.7
    brake_ramp_m: float = 0.25
    """Backing off grows from 0 at brake_range_m to full at brake_range_m - brake_ramp_m."""
    drive_on: float = 1.0
    """Forward push while an obstacle is beside the robot (and nothing is close ahead)."""
    drive_past: float = 0.3
    """Forward push while turning away from something ahead-left that is not close. Why: without
    it a robot whose target lies to its left stalls there, the right turn cancelling the target's
    left turn (random-20, 20 episodes: robot arrival 0.905 without, 0.935 with 0.3; 0.6 arrives
    as often but collides more on circle-16 and random-32)."""

    def __call__(self, scan_m: np.ndarray) -> np.ndarray:
        """(N, beams) scans in metres (beam 0 ahead, counter-clockwise) -> (N, 2) (v_x, v_z),
        unclipped (eq 9 clips after fusing)."""
        scan = np.asarray(scan_m, float)
        if scan.ndim == 1:
            scan = scan[None, :]
        ang = 2 * np.pi * np.arange(scan.shape[1]) / scan.shape[1]
        ang = np.where(ang > np.pi, ang - 2 * np.pi, ang)
        turn = np.clip((self.turn_range_m - scan) / self.turn_ramp_m, 0.0, 1.0)
        front_left = (ang > -np.pi / 9) & (ang < np.pi / 2)
        v_z = -(turn * front_left).max(axis=1)
        near = np.clip((self.brake_range_m - scan) / self.brake_ramp_m, 0.0, 1.0)
        ahead = (near * np.clip(np.cos(ang), 0.0, None)).max(axis=1)
        behind = (near * np.clip(-np.cos(ang), 0.0, None)).max(axis=1)
        # Beside on the left only: the side a right turn puts an obstacle on.
        left = (ang > np.pi / 4) & (ang < 3 * np.pi / 4)
        v_x = -ahead + behind + (self.drive_on * (turn * left).max(axis=1)
                                 + self.drive_past * (turn * front_left).max(axis=1)) * (1.0 - ahead)
        return np.stack([v_x, v_z], axis=1)


class ScriptedHNRNPolicy(HNRNPolicy):
    """Ablation `hnrn-scripted`: target controller + HMM lambda_s + eq 9, with TurnAndDrive as
    the avoidance instead of the DDPG actor."""

    name = "hnrn-scripted"

    def __init__(self, hazard_model: HazardModel | None, avoidance: TurnAndDrive | None = None, **kw):
        super().__init__(actor=None, hazard_model=hazard_model, **kw)
        self.avoidance = avoidance or TurnAndDrive()
        self.last_avoidance: np.ndarray | None = None
        """The avoidance of the last act() before exploration noise: what an imitation learns."""

    def collision_action(self, obs: Observation, v_target: np.ndarray | None = None) -> np.ndarray:
        a = self.last_avoidance = self.avoidance(obs.scan)
        if self.exploration_noise > 0:
            a = a + self._exploration(a.shape)
        return a


def make_hnrn_scripted(weights_dir=None, lambda_mode: str = "rank", fixed_lambda: float | None = None,
                       seed: int = 0, **kw) -> ScriptedHNRNPolicy:
    return ScriptedHNRNPolicy(load_hazard(weights_dir, lambda_mode), lambda_mode=lambda_mode, fixed_lambda=fixed_lambda,
                              seed=seed, **pop_additions(kw), **kw)
