"""The input of `hnrn`'s collision-avoidance actor: the last laser frames and what the fusion does.

Why more than one scan. Two robots meeting head on see mirror images of one scan; an actor that
sees only the present scan answers both the same way and cannot tell a robot that yields from
one that keeps coming. Long et al. (2018) stack the last three frames for that reason: the
difference between frames is the neighbours' motion.

Why the target command and the hazard coefficient. The executed command is eq 9's,
v = v_target + lambda2 * lambda_s * a: what an avoidance action does depends on where the target
pulls and how much weight the hazard evaluator gives it. An actor blind to both can only brake
(the safe answer to every pull), and braking against the pull is what stalls robots face to
face. Seeing them, it learns the *correction* to the target command that passes the neighbour.

The input of one robot, concatenated (MEMORY_DIM columns, float32):
- `HISTORY` frames of `numpy_actor.actor_input(scan)` (60 min-pooled sectors / max range), newest first; at
  the first step of an episode the first frame is repeated;
- the target controller's command (eqs 6-8), 2 columns;
- the robot's own velocity over its limits (v / v_max, w / w_max), 2 columns;
- lambda_s / 10, the weight eq 9 gives the action (1 column).

The paper's actor (`hnrn-paper`, `ddpg`) sees the present scan only: ACTOR_BEAMS columns. Which
of the two an actor is follows from its input size (`is_memory_actor`).
"""

from __future__ import annotations

import numpy as np

from hnrn_core.policies.numpy_actor import ACTOR_BEAMS

HISTORY = 3
MEMORY_EXTRA = 5
MEMORY_DIM = ACTOR_BEAMS * HISTORY + MEMORY_EXTRA
LAMBDA_SCALE = 10.0
"""lambda_s runs 1..10 (the HMM's ranks): divided by 10 it is an O(1) input."""


def is_memory_actor(input_dim: int) -> bool:
    return int(input_dim) == MEMORY_DIM


class ScanHistory:
    """Per-robot laser frames, newest first. `push` adds this step's frames and returns the stack;
    `peek` returns what `push` would, without keeping it (the next state of a transition)."""

    def __init__(self, frames: int = HISTORY):
        self.frames = int(frames)
        self._stack: np.ndarray | None = None  # (N, frames, beams)

    def reset(self) -> None:
        self._stack = None

    def _next(self, frame: np.ndarray) -> np.ndarray:
        n = frame.shape[0]
        if self._stack is None or self._stack.shape[0] != n:
            return np.repeat(frame[:, None, :], self.frames, axis=1)
        return np.concatenate([frame[:, None, :], self._stack[:, :-1]], axis=1)

    def push(self, frame: np.ndarray) -> np.ndarray:
        self._stack = self._next(frame)
        return self._stack.reshape(frame.shape[0], -1)

    def peek(self, frame: np.ndarray) -> np.ndarray:
        return self._next(frame).reshape(frame.shape[0], -1)


def memory_features(stack: np.ndarray, v_target: np.ndarray, velocity: np.ndarray, hazard: np.ndarray,
                    v_max_mps: float = 1.0, w_max_rps: float = 1.0) -> np.ndarray:
    """(N, MEMORY_DIM) float32 from the stacked frames (N, HISTORY * beams) and the fusion's terms."""
    vel = np.asarray(velocity, np.float64).reshape(-1, 2) / np.array([v_max_mps, w_max_rps])
    lam = np.asarray(hazard, np.float64).reshape(-1, 1) / LAMBDA_SCALE
    return np.concatenate([np.asarray(stack, np.float32), np.asarray(v_target, np.float32).reshape(-1, 2),
                           vel.astype(np.float32), lam.astype(np.float32)], axis=1)
