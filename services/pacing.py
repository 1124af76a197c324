"""Back-pressure from the learner to a lockstep world (`WorldServiceConfig.pace_by_learner`).

The trainer behind `hnrn train ddpg --distributed` (services/fleet_sampler.py) publishes on
`hnrn/<world>/learner/consumed` the last step of that world whose rows it handed to its trainer.
A paced world publishes tick T only once the learner took tick T - max_lead_steps or a later one,
so the fleet never runs more than `max_lead_steps` ahead of the trainer: the update-to-data
ratio stays the trainer's own (`TrainConfig.updates_per_step` per trainer step) on a slow or a
fast machine alike, and the CPU goes to whichever side is behind. Which rows the trainer sees,
and in which order, does not change: pacing only delays the world.

Ticks, not (episode, step): a tick numbers every state the world publishes, across episodes
(the final observation of an episode takes one of its own), and every message carries it as
`stamp_ns` = tick x dt. A lead is a difference of ticks.

Why at least MIN_LEAD_STEPS: the sampler releases a world step once rows of a step two later
came (its rows are complete then), and an episode's step 0 carries no rows (no transition ends
there). So the step the trainer can take last lags the world's newest by 3 ticks mid-episode and
by 4 just after an episode starts; with a smaller lead the world would wait for a release that
needs its own next steps.
"""

from __future__ import annotations

import threading
import time

from hnrn_core.errors import UserError
from services import messages as msg

MIN_LEAD_STEPS = 4
DEFAULT_LEAD_STEPS = 8
"""Twice the minimum: the fleet computes the next steps while the trainer runs its updates."""


class LearnerGone(UserError):
    """The learner's liveliness token went away while a paced world had to wait for it."""


class Pacer:
    """A world's view of its learner's progress. The Zenoh callbacks (`on_consumed`,
    `set_learner`) run on Zenoh's threads; `wait` blocks the world's main thread on a condition
    they notify."""

    def __init__(self, world: str, max_lead_steps: int, dt_s: float):
        if max_lead_steps < MIN_LEAD_STEPS:
            raise UserError(f"max_lead_steps must be >= {MIN_LEAD_STEPS}, got {max_lead_steps}")
        self.world, self.max_lead = world, int(max_lead_steps)
        self.dt_ns = msg.stamp_ns(1, dt_s)
        self.cond = threading.Condition()
        self.consumed = -1
        """The newest tick the learner took (-1: none yet, the world starts at tick 0)."""
        self.published = -1
        """The newest tick `wait` let out: the learner cannot have taken a later one."""
        self.learner_live = False
        self.waited_s = 0.0
        self.waits = 0
        """Ticks that had to wait."""
        self.lead_max = 0
        """The largest lead a tick went out with (its tick minus the newest consumed one then)."""
        self.started: float | None = None

    # --- Zenoh's threads --------------------------------------------------------------------
    def on_consumed(self, payload, key: str) -> None:
        """Take a consumed message; `DecodeError` for one the world must refuse (and count)."""
        c = msg.decode_consumed(payload, key)
        tick, rest = divmod(int(c.stamp_ns), self.dt_ns)
        if rest:
            raise msg.DecodeError("range", f"consumed stamp {c.stamp_ns} ns is not a multiple of dt", key)
        with self.cond:
            if tick > self.published:
                raise msg.DecodeError("range", f"consumed tick {tick}, but tick {self.published} is the newest "
                                               "this world published", key)
            if tick > self.consumed:
                self.consumed = tick
                self.cond.notify_all()

    def set_learner(self, live: bool) -> None:
        with self.cond:
            self.learner_live = live
            self.cond.notify_all()

    # --- the world's main thread ------------------------------------------------------------
    def wait(self, tick: int, stop: threading.Event, poll_s: float = 0.5) -> None:
        """Return once tick `tick` may go out (or `stop` is set); `LearnerGone` when it would have
        to wait for a learner that is gone. `poll_s`: how often a wait looks at `stop` (it wakes
        on every consumed message and liveliness change at once)."""
        now = time.monotonic()
        if self.started is None:
            self.started = now
        with self.cond:
            began = None
            while tick - self.consumed > self.max_lead and not stop.is_set():
                if not self.learner_live:
                    raise LearnerGone(f"world {self.world}: the learner's liveliness token is gone while the world "
                                      f"waits for it to take tick {tick - self.max_lead} (paced by the learner, "
                                      f"{self.max_lead} ticks ahead at most): stopping")
                if began is None:
                    began = time.monotonic()
                    self.waits += 1
                self.cond.wait(poll_s)
            if began is not None:
                self.waited_s += time.monotonic() - began
            if not stop.is_set():  # what a stopping world publishes last is not paced
                self.lead_max = max(self.lead_max, tick - self.consumed)
            self.published = max(self.published, tick)

    def stats(self) -> dict:
        span = time.monotonic() - self.started if self.started is not None else 0.0
        return {"max_lead_steps": self.max_lead, "lead_max": self.lead_max, "paced_s": round(self.waited_s, 3),
                "paced_share": round(self.waited_s / span, 4) if span > 0 else None, "paced_ticks": self.waits}
