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

from hnrn_core.errors import UserError
from hnrn_core.policies.base import Observation
from hnrn_core.policies.hazard import HazardModel
from hnrn_core.policies.hnrn import PLUS_LAMBDA_MAX, HNRNPolicy, load_hazard, pop_additions


def _scans_and_bearings(scan_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, beams) float scans (one scan becomes a batch of one) and each beam's bearing in
    radians, 0 ahead, counter-clockwise over [0, 2 pi)."""
    scan = np.asarray(scan_m, float)
    if scan.ndim == 1:
        scan = scan[None, :]
    return scan, 2 * np.pi * np.arange(scan.shape[1]) / scan.shape[1]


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
        scan, ang = _scans_and_bearings(scan_m)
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


@dataclass(frozen=True)
class CorridorAvoidance:
    """A scanned-corridor avoidance, scan only: it answers only what lies in the strip the robot
    would sweep driving straight on, and turns away from the side that strip is blocked on.

    Why (a second prior beside TurnAndDrive). TurnAndDrive turns right for anything ahead-left
    (-20 to 90 degrees): a robot whose target lies to its left along a wall, or behind a parked
    robot on its left, turns right into the wall or around the robot, and eq 9 then cancels the
    target's left turn or drives the robot in circles (circle-16 seed 1002, random-32 seed 1002:
    robots looping for the whole minute). Here something beside the robot but outside its path
    asks for nothing, and a blockage ahead-right turns it left.

    - The corridor: returns with x > 0 and |y| < radius + margin in the robot frame; the weight
      of a return fades linearly to 0 over `edge_m` outside it, so the command is continuous in
      the robot's pose (a hard edge made robots chatter between two commands at 5 Hz).
    - Turn: away from the nearer side, -max over returns left of the centre line (y > 0) of
      their closeness + max over the others (the centre line counts as right); closeness grows
      from 0 at `turn_range_m` of free gap to 1 at `turn_range_m - turn_ramp_m`. Two robots
      meeting head-on each see the other on the same side of their own heading (a half-turn
      keeps left on the left), so both turn the same way. A right-of-centre bias of 0.1 m (a
      keep-right rule) did no better in the hierarchy (seeds 1000+, random-20 / random-32,
      20 episodes: 0.75/0.05 against 0.75/0.20), nor did turning right whenever both sides are
      blocked (v_z - min(left, right); circle-16 / random-20 / random-32, 50 episodes:
      0.84/0.56/0.04 against 0.92/0.82/0.14). A nearly centred robot ahead is thus answered by
      a weak turn and the brake, unless `decisive`.
    - Brake: back off as the free gap ahead shrinks below `brake_range_m`, over the same faded
      corridor; push forward for something close behind. A brake corridor only the robot's own
      width (decisive, seeds 1000-1029) passed more robots at random-32 (0.43 against 0.13) but
      sideswiped on circle-16 (20 % of robots collided), also with the guard's side limit.
    """

    radius_m: float = 0.225
    """The robot's own radius (the default 0.225 m): the gap is measured from its front."""
    margin_m: float = 0.15
    edge_m: float = 0.15
    turn_range_m: float = 1.0
    turn_ramp_m: float = 0.6
    brake_range_m: float = 0.45
    brake_ramp_m: float = 0.25
    behind_range_m: float = 0.5
    behind_ramp_m: float = 0.25
    decisive: bool = False
    """Turn only for the side whose closeness is larger (-left if left >= right, else right)
    instead of their difference. Why: for a robot centred ahead both sides are near and the
    difference is a weak turn, so two robots meeting head-on brake and stand still facing each
    other until the stall recovery moves them (circle-4 seeds 1000-1029, scripted: 0.33
    success without, 1.00 with, bias 0.05 m). Turning away from the nearer side is
    self-reinforcing (the turn moves the obstacle further to that side), so the jump at
    left == right does not chatter."""
    bias_m: float = 0.0
    """Returns up to this far right of the centre line count as left (a keep-right rule for
    ties: two robots exactly head-on both turn right)."""

    def __call__(self, scan_m: np.ndarray) -> np.ndarray:
        """(N, beams) scans in metres (beam 0 ahead, counter-clockwise) -> (N, 2) (v_x, v_z),
        unclipped (eq 9 clips after fusing)."""
        scan, ang = _scans_and_bearings(scan_m)
        cos, sin = np.cos(ang), np.sin(ang)
        x, y = scan * cos, scan * sin
        half = self.radius_m + self.margin_m
        weight = np.clip((half + self.edge_m - np.abs(y)) / self.edge_m, 0.0, 1.0) * (x > 0)
        gap = x - self.radius_m
        close = weight * np.clip((self.turn_range_m - gap) / self.turn_ramp_m, 0.0, 1.0)
        left = y > -self.bias_m
        lt, rt = (close * left).max(axis=1), (close * ~left).max(axis=1)
        v_z = np.where(lt >= rt, -lt, rt) if self.decisive else rt - lt
        brake = (weight * np.clip((self.brake_range_m - gap) / self.brake_ramp_m, 0.0, 1.0)).max(axis=1)
        behind = np.clip((self.behind_range_m - (scan - self.radius_m)) / self.behind_ramp_m, 0.0, 1.0)
        v_x = -brake + (behind * np.clip(-cos, 0.0, None)).max(axis=1)
        return np.stack([v_x, v_z], axis=1)


AVOIDANCES = {"turn-and-drive": TurnAndDrive, "corridor": CorridorAvoidance,
              "corridor-decisive": lambda: CorridorAvoidance(decisive=True, bias_m=0.05)}
"""The scripted avoidances by name: `hnrn train ddpg --prior NAME` and `hnrn-scripted`'s
`avoidance` option."""


class ScriptedHNRNPolicy(HNRNPolicy):
    """Ablation `hnrn-scripted`: target controller + HMM lambda_s + eq 9, with a scripted
    avoidance (one of AVOIDANCES) instead of the DDPG actor."""

    name = "hnrn-scripted"

    def __init__(self, hazard_model: HazardModel | None, avoidance, **kw):
        super().__init__(actor=None, hazard_model=hazard_model, **kw)
        self.avoidance = avoidance
        self.last_avoidance: np.ndarray | None = None
        """The avoidance of the last act() before exploration noise: what an imitation learns."""

    def collision_action(self, obs: Observation, v_target: np.ndarray | None = None,
                         hazard: np.ndarray | None = None) -> np.ndarray:
        a = self.last_avoidance = self.avoidance(obs.scan)
        if self.exploration_noise > 0:
            a = a + self._exploration(a.shape)
        return a


def scripted_avoidance(name: str):
    """The scripted avoidance called `name` (AVOIDANCES), with its default parameters."""
    try:
        return AVOIDANCES[name]()
    except KeyError:
        raise UserError(f"unknown scripted avoidance {name!r}: use one of {', '.join(AVOIDANCES)}") from None


def make_hnrn_scripted(weights_dir=None, lambda_mode: str = "rank", fixed_lambda: float | None = None,
                       seed: int = 0, avoidance: str = "corridor", lambda_max: float | None = PLUS_LAMBDA_MAX,
                       **kw) -> ScriptedHNRNPolicy:
    kw["lambda_max"] = lambda_max
    kw.setdefault("recovery_mode", "quick")
    return ScriptedHNRNPolicy(load_hazard(weights_dir, lambda_mode), scripted_avoidance(avoidance), lambda_mode=lambda_mode,
                              fixed_lambda=fixed_lambda, seed=seed, **pop_additions(kw), **kw)
