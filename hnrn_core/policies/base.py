"""The one policy interface every method shares (HNRN, ORCA, supervised, end-to-end RL, ...).

A policy sees a batch of robots at once (N = 1 in a distributed agent process) and returns
normalized actions (v_x, v_z) in [-1, 1]^2; `to_cmd_vel` scales them to (v m/s, w rad/s).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from hnrn_core.config import WorldConfig
from hnrn_core.policies.numpy_actor import NumpyActor, actor_input


@dataclass(frozen=True)
class Observation:
    """What each robot knows at one step: its own scan, pose, velocity and target."""

    scan: np.ndarray  # (N, beams) metres
    pose: np.ndarray  # (N, 3) x, y, yaw
    velocity: np.ndarray  # (N, 2) v m/s, w rad/s
    goal: np.ndarray  # (N, 2)
    radius: np.ndarray  # (N,)
    active: np.ndarray  # (N,) bool: not arrived, collided or lost
    range_max_m: float = 3.5
    robot_ids: np.ndarray | None = None  # (N,) global indices, for policies keeping per-robot state

    @property
    def n_robots(self) -> int:
        return int(self.pose.shape[0])


@runtime_checkable
class Policy(Protocol):
    """What the roll-out, an evaluation and an agent process call on any policy. `PolicyBase`
    implements the optional hooks (every shipped policy derives from it), so no caller looks a
    hook up by name."""

    name: str

    def reset(self, n_robots: int, seed: int = 0) -> None:
        """Start an episode: clear per-robot memory (filters, histories)."""

    def act(self, obs: Observation) -> np.ndarray:
        """Normalized actions (N, 2) in [-1, 1]."""

    def set_scenario(self, scenario) -> None:
        """The map of the episode about to run (walls, static obstacles)."""


class PolicyBase:
    """A `Policy` with the optional hooks as no-ops: a policy overrides what it uses.

    The attributes below the hooks are what an agent process reads to learn online (the actor a
    learner's weights replace, the actor's input and action of the last step); a policy without
    a DDPG actor keeps the defaults, and an agent then records the plain scan input and the
    action itself."""

    name: str = ""
    engagement = None
    """How often each of HNRN's additions changed the fused command (`hnrn.Engagement`); None: a
    policy with nothing of the kind to count."""
    actor: NumpyActor | None = None
    """The DDPG actor whose weights a learner publishes; None: no actor."""
    actor_version: int = 0
    """The learner's version of `actor` (0: as loaded)."""
    takes_actor_updates: bool = False
    """True: `set_actor_params` swaps the actor (an agent offers it the learner's weights)."""
    exploration_noise: float = 0.0
    """Std of the exploration noise on the actor's action (an agent's noise schedule sets it)."""
    last_actor_input: np.ndarray | None = None
    """What the actor saw at the last `act` (None: no actor ran)."""
    last_collision_action: np.ndarray | None = None
    """The actor's action at the last `act`, noise included (None: the action is the command)."""

    def reset(self, n_robots: int, seed: int = 0) -> None:
        raise NotImplementedError

    def act(self, obs: Observation) -> np.ndarray:
        raise NotImplementedError

    def set_scenario(self, scenario) -> None:
        """Only a policy that plans with the map (ORCA) keeps it."""

    def set_actor_params(self, params: dict[str, np.ndarray], version: int) -> None:
        raise TypeError(f"policy {self.name!r} has no actor that a learner updates")

    def peek_actor_input(self, obs: Observation) -> np.ndarray:
        """What the actor would see at `obs` (the next state of a transition), without keeping
        anything: the scan input by default."""
        return actor_input(obs.scan, obs.range_max_m)


class ActorPolicy(PolicyBase):
    """A policy around a DDPG actor that a learner updates between steps."""

    takes_actor_updates = True

    def set_actor_params(self, params: dict[str, np.ndarray], version: int) -> None:
        """Swap the actor between steps (the learner publishes new versions); filters are kept."""
        self.actor = NumpyActor.from_params(params)
        self.actor_version = version


def to_cmd_vel(action: np.ndarray, config: WorldConfig) -> np.ndarray:
    """Normalized (v_x, v_z) in [-1, 1] -> (v m/s, w rad/s)."""
    a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    return a * np.array([config.v_max_mps, config.w_max_rps])
