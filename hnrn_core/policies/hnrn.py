"""The HNRN policy: target controller + DDPG collision actor + HMM hazard, fused by eq 9.

    v = clip(lambda1 * v_target + lambda2 * lambda_s * v_collision, -1, 1),  lambda1 = 1, lambda2 = 0.4

numpy only (no torch, no numba): this is what a deployed agent runs. Weights come from
`hnrn_core/weights/` unless `weights_dir` says otherwise: `hnrn` runs the memory actor
(actor.npz, hnrn_core/policies/actor_memory.py), `hnrn-paper` and `ddpg` the paper's scan-only
actor (actor_paper.npz); both with the HMM (hmm.npz).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hnrn_core.errors import UserError
from hnrn_core.policies.actor_memory import ScanHistory, is_memory_actor, memory_features
from hnrn_core.policies.approach import ClearApproach
from hnrn_core.policies.base import ActorPolicy, Observation
from hnrn_core.policies.hazard import HazardFilter, HazardModel
from hnrn_core.policies.numpy_actor import NumpyActor, actor_input
from hnrn_core.policies.one_robot import fuse_one, target_velocity_one
from hnrn_core.policies.recovery import RecoveryConfig, StallRecovery
from hnrn_core.policies.safety import SpeedGuard
from hnrn_core.policies.target import target_velocity

WEIGHTS_DIR = Path(__file__).resolve().parent.parent / "weights"
LAMBDA1 = 1.0
LAMBDA2 = 0.4
LAMBDA_MODES = ("rank", "expected", "fixed")
LAMBDA_MAX = 5.0
"""The cap on lambda_s of the memory actor's training roll-outs and of the scan-only actor with
the additions (ours; the paper's ranks run 1..10). At 5 the avoidance term can move the fused
command by up to 0.4 x 5 = 2, the whole range of a component, so the actor can steer anywhere;
above it a scan-only avoidance outweighs the target so far that a robot in a crowd drives
wherever it pushes. The shipped `hnrn` deploys without it (make_hnrn says why); `hnrn-paper` has
none."""
PLUS_LAMBDA_MAX = 6.0
"""The cap of `hnrn-plus` and `hnrn-scripted`: each avoidance has the cap it measured best with
(at 5, `hnrn-scripted` collided more on circle-16)."""


class Engagement:
    """Robot-steps (active robots only) in which each addition engaged: `recovery` (in a stall
    detour or its turn in place), `approach` (lambda_s lowered by the clear approach), `guard`
    (the speed guard changed the fused command). `counting` False skips the bookkeeping (an
    agent process, every step)."""

    NAMES = ("recovery", "approach", "guard")

    def __init__(self, counting: bool = True):
        self.counting = counting
        self.steps = 0
        self.counts = dict.fromkeys(self.NAMES, 0)

    def add(self, name: str, active: np.ndarray, engaged: np.ndarray) -> None:
        self.counts[name] += int(np.count_nonzero(np.asarray(engaged, bool) & np.asarray(active, bool)))

    def shares(self) -> dict[str, float]:
        """{name: share of active robot-steps}; NaN before any step."""
        return {f"{k}_share": (v / self.steps if self.steps else float("nan")) for k, v in self.counts.items()}


def fuse(v_target: np.ndarray, v_collision: np.ndarray, hazard: np.ndarray,
         lambda1: float = LAMBDA1, lambda2: float = LAMBDA2) -> np.ndarray:
    """Eq 9, clipped per component to [-1, 1]."""
    h = np.asarray(hazard, float).reshape(-1, 1)
    return np.clip(lambda1 * np.asarray(v_target, float) + lambda2 * h * np.asarray(v_collision, float), -1.0, 1.0)


class HNRNPolicy(ActorPolicy):
    """All robots of a batch at once; per-robot hazard filters keep their state between calls."""

    name = "hnrn"

    def __init__(self, actor: NumpyActor, hazard_model: HazardModel | None, lambda_mode: str = "rank",
                 fixed_lambda: float | None = None, exploration_noise: float = 0.0, seed: int = 0,
                 lambda1: float = LAMBDA1, lambda2: float = LAMBDA2, actor_version: int = 0,
                 noise_correlation: float = 0.0, recovery: StallRecovery | None = None,
                 guard: SpeedGuard | None = None, lambda_max: float | None = None,
                 approach: ClearApproach | None = None):
        if lambda_mode not in LAMBDA_MODES:
            raise UserError(f"unknown lambda mode {lambda_mode!r}: use one of {', '.join(LAMBDA_MODES)}")
        if lambda_mode == "fixed" and fixed_lambda is None:
            raise UserError("lambda mode 'fixed' needs a value: pass --fixed-lambda X (e.g. 5)")
        if lambda_mode != "fixed" and hazard_model is None:
            raise UserError(f"lambda mode {lambda_mode!r} needs the HMM (hmm.npz): run `hnrn train hmm`")
        self.actor = actor
        self.hazard_model = hazard_model
        self.lambda_mode = lambda_mode
        self.fixed_lambda = None if fixed_lambda is None else float(fixed_lambda)
        self.exploration_noise = float(exploration_noise)
        if not 0.0 <= noise_correlation < 1.0:
            raise UserError(f"noise correlation must be in [0, 1), got {noise_correlation}")
        self.noise_correlation = float(noise_correlation)
        self.lambda1, self.lambda2 = float(lambda1), float(lambda2)
        self.actor_version = actor_version
        self.recovery = recovery
        """Stall recovery (hnrn_core/policies/recovery.py), on in the deployed and evaluated `hnrn`,
        off in training roll-outs and in the ablation `hnrn-paper` (the paper's hierarchy)."""
        self.guard = guard
        """Speed guard after eq 9 (hnrn_core/policies/safety.py); on and off like `recovery`."""
        if lambda_max is not None and not lambda_max >= 1.0:
            raise UserError(f"lambda_max must be at least 1 (lambda_s runs 1..10), got {lambda_max}")
        self.lambda_max = None if lambda_max is None else float(lambda_max)
        """Cap on the HMM's lambda_s (None: the paper's 1..10). Ours, on in the shipped `hnrn`
        (LAMBDA_MAX): above it the avoidance outweighs the target so far that a robot in a crowd
        drives wherever the avoidance pushes it (random-20 seed 1001: 4 m away from its target at
        lambda_s 7-10)."""
        self.approach = approach
        """Clear approach (hnrn_core/policies/approach.py): lambda_s lowered where the straight way
        to the steering point is free; on and off like `recovery`."""
        self._seed = seed
        self.engagement = Engagement()
        """How often each addition changed what eq 9 alone would do, over every act() since
        construction (not cleared by `reset`: an evaluation reads it after all its episodes)."""
        self.reset(1, seed)

    def reset(self, n_robots: int, seed: int = 0) -> None:
        self.rng = np.random.default_rng(seed)
        self._filter = None
        self._n = int(n_robots)
        self.last_collision_action = np.zeros((n_robots, 2))
        self.last_hazard = np.ones(n_robots)
        self.last_actor_input = None
        self._noise = None
        self._history = ScanHistory()
        self._last_goal = None
        if self.recovery is not None:
            self.recovery.reset(n_robots)

    def _hazard(self, obs: Observation) -> np.ndarray:
        if self.lambda_mode == "fixed":
            return np.full(obs.n_robots, self.fixed_lambda)
        if self._filter is None or self._filter.n_robots != obs.n_robots:
            self._filter = HazardFilter(self.hazard_model, obs.n_robots, mode=self.lambda_mode)
        feats = self.hazard_model.features(obs.scan, obs.range_max_m)
        hazard = self._filter.update(feats, obs.active)
        return hazard if self.lambda_max is None else np.minimum(hazard, self.lambda_max)

    @property
    def memory(self) -> bool:
        """The actor sees the scan history and the fusion's terms (actor_memory.py), not the
        present scan alone."""
        return self.actor is not None and is_memory_actor(self.actor.input_dim)

    def actor_features(self, obs: Observation, v_target: np.ndarray, hazard: np.ndarray | None = None) -> np.ndarray:
        """What the actor sees: the present scan (the paper's actor), or the scan history, the
        target command, the robot's velocity and lambda_s (a memory actor; this call keeps the
        frame)."""
        if not self.memory:
            return actor_input(obs.scan, obs.range_max_m)
        stack = self._history.push(actor_input(obs.scan, obs.range_max_m))
        return memory_features(stack, v_target, obs.velocity, self.last_hazard if hazard is None else hazard)

    def peek_actor_input(self, obs: Observation) -> np.ndarray:
        """What the actor would see at `obs` (the next state of a transition) without keeping the
        frame; a memory actor's lambda_s and steering point are the last ones (the hazard filter
        and the stall recovery move on at `act`)."""
        if not self.memory:
            return actor_input(obs.scan, obs.range_max_m)
        goal = obs.goal if self._last_goal is None or self._last_goal.shape != obs.goal.shape else self._last_goal
        stack = self._history.peek(actor_input(obs.scan, obs.range_max_m))
        return memory_features(stack, target_velocity(obs.pose, goal), obs.velocity, self.last_hazard)

    def collision_action(self, obs: Observation, v_target: np.ndarray | None = None,
                         hazard: np.ndarray | None = None) -> np.ndarray:
        """The DDPG action (with exploration noise when training), in [-1, 1]."""
        if v_target is None:
            v_target = target_velocity(obs.pose, obs.goal)
        x = self.actor_features(obs, v_target, hazard)
        self.last_actor_input = x
        a = self.actor(x)
        if self.exploration_noise > 0:
            a = np.clip(a + self._exploration(a.shape), -1.0, 1.0)
        return a

    def _exploration(self, shape) -> np.ndarray:
        """Gaussian noise of std `exploration_noise`; with `noise_correlation` rho > 0 an AR(1)
        process n_t = rho n_(t-1) + sqrt(1 - rho^2) e_t of the same std (the temporally correlated
        exploration of the DDPG paper's Ornstein-Uhlenbeck noise). Why: passing a robot takes a
        turn held for a second or more; white noise at 10 Hz averages out within a few steps."""
        e = self.rng.normal(0.0, self.exploration_noise, shape)
        rho = self.noise_correlation
        if rho == 0.0:
            return e
        if self._noise is None or self._noise.shape != shape:
            self._noise = e
        else:
            self._noise = rho * self._noise + np.sqrt(1.0 - rho * rho) * e
        return self._noise

    def act(self, obs: Observation) -> np.ndarray:
        one = obs.n_robots == 1  # an agent process: eqs 6-9 on floats, the same values (one_robot.py)
        goal = obs.goal if self.recovery is None else self.recovery.targets(obs)
        self._last_goal = goal
        v_target = target_velocity_one(obs.pose, goal) if one else target_velocity(obs.pose, goal)
        hazard = self._hazard(obs)
        count = self.engagement.counting
        if self.approach is not None:
            hmm_hazard = hazard
            if one:
                # the approach's own first test on floats (it returns lambda_s as it is when the
                # steering point is beyond `within_m` or lambda_s is at its floor already): one
                # robot far from its target skips a dozen numpy calls on (1,) arrays, each paid
                # on cold caches in an agent; the same np.hypot of the same differences
                (px, py, _), = obs.pose.tolist()
                (gx, gy), = np.asarray(goal, np.float64).tolist()
                distance = float(np.hypot(gx - px, gy - py))
                if distance < self.approach.within_m and hazard[0] > self.approach.lambda_s:
                    hazard = self.approach(hazard, obs.scan, v_target, np.array([distance]), obs.radius, obs.range_max_m)
            else:
                pose = obs.pose
                distance = np.hypot(goal[:, 0] - pose[:, 0], goal[:, 1] - pose[:, 1])
                hazard = self.approach(hazard, obs.scan, v_target, distance, obs.radius, obs.range_max_m)
            if count:
                self.engagement.add("approach", obs.active, hazard < hmm_hazard)
        a_col = self.collision_action(obs, v_target, hazard)
        self.last_collision_action = a_col
        self.last_hazard = hazard
        v = (fuse_one if one else fuse)(v_target, a_col, hazard, self.lambda1, self.lambda2)
        if self.guard is not None:
            fused = v
            v = self.guard(v, obs.scan, obs.radius)
            if count:
                self.engagement.add("guard", obs.active, np.any(v != fused, axis=1))
        if self.recovery is None:
            if count:
                self.engagement.steps += int(np.count_nonzero(obs.active))
            return v
        if count:
            self.engagement.add("recovery", obs.active, self.recovery.detouring | (self.recovery.turning != 0.0))
            self.engagement.steps += int(np.count_nonzero(obs.active))
        return self.recovery.turn_in_place(v)


PLUS_EXTRA = 4
"""hnrn-plus actor inputs beyond the scan: target command (2) and own velocity (2)."""


def command_and_velocity(obs: Observation, v_target: np.ndarray, v_max_mps: float = 1.0,
                         w_max_rps: float = 1.0) -> np.ndarray:
    """(N, PLUS_EXTRA) float32: the target controller's command and the robot's own velocity over
    its limits (defaults 1 m/s, 1 rad/s)."""
    vel = np.asarray(obs.velocity, float) / np.array([v_max_mps, w_max_rps])
    return np.concatenate([np.asarray(v_target, np.float32), vel.astype(np.float32)], axis=1)


def residual_input(obs: Observation, v_target: np.ndarray, v_max_mps: float = 1.0, w_max_rps: float = 1.0) -> np.ndarray:
    """hnrn-plus actor input (N, 60 + 4): scan features, the target controller's command, and the
    robot's own velocity / limits (without it a scan cannot tell approaching from backing off)."""
    return np.concatenate([actor_input(obs.scan, obs.range_max_m),
                           command_and_velocity(obs, v_target, v_max_mps, w_max_rps)], axis=1)


class HNRNPlusPolicy(HNRNPolicy):
    """hnrn-plus, our variant beside the paper's HNRN (which it does not replace). Same hierarchy:
    target controller, HMM hazard lambda_s, eq-9 fusion; but the actor also sees the target
    controller's command (a residual policy: it learns the *correction* to v_target) and is trained
    with the hybrid reward (progress + arrival + collision) instead of the collision-only reward.

    Why: with a scan-only actor the fused command can cancel exactly (target pulls forward,
    avoidance pushes back with 0.4 * lambda_s weight) and the robot stands still until the time
    cap; a collision-only reward has no reason to prefer passing an obstacle over braking in front
    of it. Knowing which way the target pulls, the actor can steer around instead."""

    name = "hnrn-plus"

    def actor_features(self, obs: Observation, v_target: np.ndarray, hazard: np.ndarray | None = None) -> np.ndarray:
        return residual_input(obs, v_target)


class ActorOnlyPolicy(HNRNPolicy):
    """Ablation 'ddpg': the collision actor alone, no target, no hazard (it only avoids)."""

    name = "ddpg"

    def __init__(self, actor: NumpyActor, exploration_noise: float = 0.0, seed: int = 0):
        super().__init__(actor, None, lambda_mode="fixed", fixed_lambda=1.0, exploration_noise=exploration_noise, seed=seed)

    def act(self, obs: Observation) -> np.ndarray:
        a = self.collision_action(obs)
        self.last_collision_action = a
        return a


def _dir(weights_dir) -> Path:
    return WEIGHTS_DIR if weights_dir is None else Path(weights_dir)


def load_hazard(weights_dir, lambda_mode: str) -> HazardModel | None:
    """The weights directory's hmm.npz, or None when lambda_s is fixed (no HMM needed)."""
    return None if lambda_mode == "fixed" else HazardModel.load(_dir(weights_dir) / "hmm.npz")


RECOVERY_MODES = {
    "full": RecoveryConfig(gap_step_deg=5.0, still_s=4.5),
    "quick": RecoveryConfig(gap_step_deg=5.0),
    "side": RecoveryConfig(),
    "window": RecoveryConfig(still_s=None, turn_first_deg=None),
}
"""The stall recovery's variants. `full` (hnrn's): a robot standing still for 4.5 s (or without
progress for 8 s) is stalled, turns in place and detours along the free corridor nearest its
target bearing; `quick` is the same from 3 s of standstill (hnrn-plus and hnrn-scripted, whose
avoidance stands still only when stuck); `side` detours perpendicular to the target bearing;
`window` stalls a robot only after 8 s without progress and does not turn in place (ablations).
Why 4.5 s for hnrn: its memory actor waits for a crossing neighbour to clear the way and then
drives on, which a 3 s trigger interrupts with a detour (decision seeds 20000-20019: circle-16
17.8 -> 15.9 s, recovery active in 3.4 -> 0.8 % of robot-steps; random-32 success 0.85 -> 0.95)."""


def additions(recovery: bool = True, guard: bool = True, lambda_max: float | None = LAMBDA_MAX,
              side_guard: bool = False, recovery_mode: str = "full", approach: bool = True,
              front_guard: bool = False) -> dict:
    """The factories' options for our additions to the paper's hierarchy, as constructor
    arguments: stall recovery (`recovery_mode`, see RECOVERY_MODES), speed guard (its side limit
    only with `side_guard`), the cap on lambda_s (None: no cap), the clear approach."""
    if recovery_mode not in RECOVERY_MODES:
        raise UserError(f"unknown recovery mode {recovery_mode!r}: use one of {', '.join(RECOVERY_MODES)}")
    return {"recovery": StallRecovery(RECOVERY_MODES[recovery_mode]) if recovery else None,
            "guard": SpeedGuard(side=side_guard, front=front_guard) if guard else None, "lambda_max": lambda_max,
            "approach": ClearApproach() if approach else None}


def pop_additions(options: dict) -> dict:
    """Take `additions`' options out of a factory's keyword options (defaults for the missing
    ones) and return the constructor arguments they make."""
    names = ("recovery", "guard", "lambda_max", "side_guard", "recovery_mode", "approach", "front_guard")
    return additions(**{k: options.pop(k) for k in names if k in options})


def _make_fused(cls, actor_file: str, weights_dir, lambda_mode: str, exploration_noise: float, seed: int,
                fixed_lambda: float | None, **kw):
    actor = NumpyActor.from_npz(_dir(weights_dir) / actor_file)
    hmm = load_hazard(weights_dir, lambda_mode)
    return cls(actor, hmm, lambda_mode=lambda_mode, fixed_lambda=fixed_lambda, exploration_noise=exploration_noise,
               seed=seed, **pop_additions(kw), **kw)


def make_hnrn(weights_dir=None, lambda_mode: str = "rank", exploration_noise: float = 0.0, seed: int = 0,
              fixed_lambda: float | None = None, **kw) -> HNRNPolicy:
    """The shipped `hnrn`: the memory actor, the HMM's lambda_s over the paper's full 1..10, and
    the additions: stall recovery, clear approach, speed guard with its front limit (the one the
    actor trained with). The actor trained with lambda_s capped at LAMBDA_MAX; deployed without
    the cap it brings random-32 home more often with the recovery engaging less (decision seeds
    20000-20019: success 0.95 -> 1.00, recovery 4.3 -> 1.8 % of robot-steps; circle-16 and
    random-20 0.3-1.2 s slower). `--lambda-max 5` restores the cap."""
    kw.setdefault("front_guard", True)
    kw.setdefault("lambda_max", None)
    return _make_fused(HNRNPolicy, "actor.npz", weights_dir, lambda_mode, exploration_noise, seed, fixed_lambda, **kw)


def make_hnrn_paper(weights_dir=None, lambda_mode: str = "rank", exploration_noise: float = 0.0, seed: int = 0,
                    fixed_lambda: float | None = None, **kw) -> HNRNPolicy:
    """Ablation `hnrn-paper`: the paper's hierarchy exactly (its scan-only actor trained with the
    collision-only reward, actor_paper.npz; memoryless eq 9, lambda_s over the full 1..10; no
    stall recovery, speed guard or clear approach)."""
    kw.update(recovery=False, guard=False, lambda_max=None, approach=False)
    return _make_fused(HNRNPolicy, "actor_paper.npz", weights_dir, lambda_mode, exploration_noise, seed, fixed_lambda, **kw)


def make_hnrn_plus(weights_dir=None, lambda_mode: str = "rank", exploration_noise: float = 0.0, seed: int = 0,
                   fixed_lambda: float | None = None, side_guard: bool = True, lambda_max: float | None = PLUS_LAMBDA_MAX,
                   **kw) -> HNRNPlusPolicy:
    kw.setdefault("recovery_mode", "quick")
    """hnrn-plus with the speed guard's side limit on: it removes the residual actor's sideswipes
    (table seeds 0-99, circle-16 0.25 -> 0.93). For `hnrn` the side limit is off: there it
    changed circle-16 / random-20 / random-32 by -0.03 / +0.04 / -0.04, and it doubled the
    scripted avoidance's collisions on circle-16."""
    return _make_fused(HNRNPlusPolicy, "actor_plus.npz", weights_dir, lambda_mode, exploration_noise, seed,
                       fixed_lambda, side_guard=side_guard, lambda_max=lambda_max, **kw)


def make_ddpg_only(weights_dir=None, exploration_noise: float = 0.0, seed: int = 0, **_ignored) -> ActorOnlyPolicy:
    return ActorOnlyPolicy(NumpyActor.from_npz(_dir(weights_dir) / "actor_paper.npz"), exploration_noise, seed)
