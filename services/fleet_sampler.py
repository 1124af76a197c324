"""The trainer's experience from a fleet: agent processes over Zenoh, fed by world services.

`FleetSampler` is a sampler of `hnrn_core.training.ddpg_loop.Trainer` (the interface is in
hnrn_core/training/samplers.py): the trainer process becomes the fleet's learner. It declares
the learner's liveliness token of every world (the worlds wait for it before step 0), takes
the agents' transitions from `hnrn/<world>/*/experience`, and publishes on
`hnrn/<world>/learner/actor` the trainer's actor when it beats the one the agents run (they
check every version, layout and sha256 before swapping).

Publication. After each periodic evaluation (`offer`) the trainer's current actor and the one
the agents run are evaluated with the trainer's evaluation on the same fresh seeds (never the
periodic evaluation's, so the running actor was not chosen on them), and the first goes out
when its (success rate, robot success rate) is higher. Why not against the running actor's own
periodic-evaluation score: that score is the one it was picked on, the best of many noisy
draws, which an actor as good then rarely beats. On fresh seeds an actor as good as the running
one wins about half the checks, and a worse one stays out. The agents' actor is also the run's
best (`chooses_best`), and while it lags the trainer's the anchor to the prior holds tighter
(TrainConfig.stale_anchor_weight): without that the trainer's actor lost every check
(docs/benchmarks.md, Learning).

Order. The trainer must see the rows in an order that does not depend on message timing: with
one world in lockstep, the in-process sampler's. Each agent sends one transition per message
(the training fleet runs them with --experience-batch 1), tagged with the (episode, step) of the
state it ends in. A world's step is released once a message of a step two later has come (in
lockstep every agent sent its transition into step s before the world could publish step s + 1,
so all of step s's rows are in by then), or after `quiet_s` without any message from that world
(its last step). Released steps go to the trainer in release order, each step's rows in robot
index order, `len(worlds)` world steps per trainer step (the in-process sampler steps every
world once per trainer step). A row arriving after its step went out is still learned from, and
counted (`late_rows`).

Pacing. After each trainer step it publishes on `hnrn/<world>/learner/consumed` the last step of
each world it handed to the trainer; the training fleet's worlds are paced by it
(services/pacing.py): none runs more than a few steps ahead, so the trainer takes
`len(worlds)` world steps per trainer step, its own update-to-data ratio, however slow its
updates. `lead_max` in `stats()` is, per world, the largest lead of a received row over the
last step handed to the trainer (in steps), paced or not.

Without pacing, when the trainer falls behind (an evaluation, or updates slower than the fleet
produces), more than `max_backlog` world steps wait: the next trainer step then takes them
all, so the backlog never grows without bound (counted in `catch_up_steps`).
"""

from __future__ import annotations

import queue
import time
from typing import Callable

import numpy as np

from hnrn_core.config import WorldConfig
from hnrn_core.policies.numpy_actor import NumpyActor
from hnrn_core.training.periodic_eval import evaluation_key
from hnrn_core.training.samplers import SamplerEnded
from services import messages as msg
from services.transport import ZenohConfig, declare_recorded_publisher, open_session


CHECK_SEED = 1_000_000
"""The publication check of the actor of update u runs on seeds CHECK_SEED + u, ...: apart from
the periodic evaluation's (10 000 on), the final evaluation's (0-99) and any a user picks to
confirm a run on."""


class FleetEnded(SamplerEnded):
    """The fleet stopped producing experience (a world or the router ended)."""


class FleetSampler:
    def __init__(self, trainer, worlds: list[str], start: Callable[[dict], str], alive: Callable[[], bool],
                 stop: Callable[[], None], quiet_s: float = 1.0, max_backlog: int = 200, wait_s: float = 120.0,
                 extra_stats: Callable[[], dict] | None = None):
        """`start(params)` starts the fleet with these actor parameters (its agents' first actor)
        and returns the router endpoint; `alive()` says whether it still runs; `stop()` ends it.
        `wait_s`: how long a trainer step may wait for experience before the fleet counts as gone;
        `extra_stats()`: more of `stats()` (what the fleet's episodes were, once it stopped)."""
        self.extra_stats = extra_stats
        self.trainer = trainer
        self.worlds = list(worlds)
        self._start, self._alive, self._stop = start, alive, stop
        self.quiet_s, self.max_backlog, self.wait_s = float(quiet_s), int(max_backlog), float(wait_s)
        self.obs_dim = trainer.agent.obs_dim
        self.session = None
        self.inbox: queue.SimpleQueue = queue.SimpleQueue()
        self.pending: dict[str, dict[tuple[int, int], dict[int, msg.Experience]]] = {w: {} for w in self.worlds}
        self.top: dict[str, tuple[int, int] | None] = {w: None for w in self.worlds}
        self.heard: dict[str, float] = {w: 0.0 for w in self.worlds}
        self.released: dict[str, set] = {w: set() for w in self.worlds}
        self.ready: list[tuple[str, tuple[int, int], list]] = []
        self.version = 0
        self.behaviour_updates = trainer.agent.updates
        """The trainer's update count of the actor the agents run (a resume restores it)."""
        self.running: dict | None = None
        """The actor parameters the agents run (their first, then the last published)."""
        self.checks: list[dict] = []
        """Every publication check: update, both keys, whether it went out."""
        self.rejected = 0
        self.late_rows = 0
        self.catch_up_steps = 0
        self.rows = 0
        self.first_row_t: float | None = None
        self.last_row_t: float | None = None
        self.started_t: float | None = None
        self.updates_at_start = 0
        self.world_episodes = [0] * len(self.worlds)
        """Per world, the episodes whose rows came (a resumed run's fleet starts past them)."""
        self.dt_ns = msg.stamp_ns(1, WorldConfig().dt_s)
        self.consumed: dict[str, msg.Consumed | None] = {w: None for w in self.worlds}
        """Per world, the last step handed to the trainer."""
        self.consumed_rows = {w: 0 for w in self.worlds}
        self.consumed_pubs: dict = {}
        self.lead_max = {w: 0 for w in self.worlds}

    # --- the interface of a sampler ---------------------------------------------------------
    chooses_best = True
    """The run's best actor is the one the agents run: each beat the one before on fresh seeds,
    where the periodic evaluation's best is the luckiest of many noisy draws."""

    def reset(self) -> None:
        pass  # the fleet's worlds run their own episodes

    def set_actor(self, params, updates: int) -> None:
        pass  # agents only ever get checked actors (offer)

    def offer(self, params, updates: int) -> None:
        """The publication check of the trainer's actor `params` (its own copy, as
        `agent.actor_params()` gives) against the running one."""
        evaluate = self.trainer.eval_fn
        if self.session is None or evaluate is None:  # `running` is set once the fleet started
            return
        seed = CHECK_SEED + int(updates)
        actor = NumpyActor.from_params(params)
        candidate = evaluation_key(evaluate(actor, seed=seed))
        running = evaluation_key(evaluate(NumpyActor.from_params(self.running), seed=seed))
        out = candidate > running
        self.checks.append({"update": int(updates), "candidate": list(candidate), "running": list(running),
                            "published": out})
        self.trainer.log_line({"publication_check": self.checks[-1]})  # as each check is made
        if out:
            self._publish(actor, candidate, updates)

    def _publish(self, actor: NumpyActor, key: tuple[float, float], updates: int) -> None:
        """Send `actor` (evaluated to `key` by its check) to the agents; it becomes the run's best."""
        self.version += 1
        payload = msg.encode_actor(self.version, actor.params, int(updates), "learner", time.time_ns())
        for pub in self.pubs.values():
            pub.put(payload)
        self.running, self.behaviour_updates = actor.params, int(updates)
        # a resumed run's fleet starts with it (the agents' actor, not the trainer's)
        actor.save_npz(self.trainer.run_dir / "actor_fleet.npz")
        self.trainer.keep_best(actor, key, updates)

    def stats(self) -> dict:
        span = (self.last_row_t or 0.0) - (self.first_row_t or 0.0)
        train_s = time.monotonic() - self.started_t if self.started_t else 0.0
        updates = self.trainer.agent.updates - self.updates_at_start
        return {"fleet": {"worlds": self.worlds, "rows": self.rows,
                          "experience_per_s": self.rows / span if span > 0 else None,
                          "updates_per_s": updates / train_s if train_s > 0 else None,
                          "late_rows": self.late_rows, "catch_up_steps": self.catch_up_steps,
                          "lead_max": dict(self.lead_max),
                          "rejected": self.rejected, "published": [c for c in self.checks if c["published"]],
                          "checks": len(self.checks),
                          **(self.extra_stats() if self.extra_stats is not None else {})}}

    def close(self) -> None:
        try:
            self._stop()
        finally:
            if self.session is not None:
                for sub in self.subs:
                    sub.undeclare()
                self.session.close()
                self.session = None

    def step(self) -> float:
        if self.session is None:
            self._open()
        deadline = time.monotonic() + self.wait_s
        want = len(self.worlds)
        while len(self.ready) < want:
            self._drain()
            self._release(time.monotonic())
            if len(self.ready) >= want:
                break
            if not self._alive() or time.monotonic() > deadline:
                error = getattr(getattr(self, "fleet", None), "error", None)
                raise FleetEnded(f"the fleet stopped ({error or 'its worlds ended'})" if not self._alive()
                                 else f"no experience for {self.wait_s:.0f} s")
            time.sleep(0.002)
        take = len(self.ready) if len(self.ready) > self.max_backlog else want
        if take > want:
            self.catch_up_steps += take - want
        batch, self.ready = self.ready[:take], self.ready[take:]
        rewards = []
        advanced = set()
        for world, k, rows in batch:
            for e in rows:
                self.trainer.agent.add(e.transition())
                rewards.append(e.reward)
                self.rows += e.rows
                self.consumed_rows[world] += e.rows
            last = self.consumed[world]
            if rows and (last is None or rows[0].stamp_ns > last.stamp_ns):
                self.consumed[world] = msg.Consumed(rows[0].stamp_ns, k[1], k[0], world)
                advanced.add(world)
        self._publish_consumed(advanced)
        r = np.concatenate(rewards) if rewards else np.zeros(0)
        return float(r.mean()) if r.size else float("nan")

    def _publish_consumed(self, worlds) -> None:
        for w in worlds:
            pub, c = self.consumed_pubs.get(w), self.consumed[w]
            if pub is not None:
                pub.put(msg.encode_consumed(msg.Consumed(c.stamp_ns, c.step, c.episode, w, self.trainer.agent.updates,
                                                         self.consumed_rows[w])),
                        attachment=msg.encode_attachment(c.stamp_ns, c.step, c.episode))

    # --- Zenoh ------------------------------------------------------------------------------
    def _open(self) -> None:
        import zenoh

        t = self.trainer
        fleet_actor = t.run_dir / "actor_fleet.npz"
        # The agents start with the actor they last ran (a resumed run), else the trainer's.
        resumed = fleet_actor.exists()
        params = NumpyActor.from_npz(fleet_actor).params if resumed else t.agent.actor_params()
        self.running = params
        if not resumed:
            self.behaviour_updates = t.agent.updates
        if not (t.run_dir / "actor_best.npz").exists():  # no prior evaluated: the first actor is the best so far
            t.keep_best(NumpyActor.from_params(params), (-1.0, -1.0), t.agent.updates)
        endpoint = self._start(params)
        self.session = open_session(ZenohConfig(mode="client", connect=[endpoint]))
        self.pubs = {w: declare_recorded_publisher(
            self.session, msg.actor_key(w), zenoh.Encoding(msg.MESSAGE_TYPES["actor"].zenoh_encoding),
            zenoh.CongestionControl.BLOCK, cache_samples=1) for w in self.worlds}
        # Express: a paced world waits for this small message, it must not wait in a batch.
        self.consumed_pubs = {w: declare_recorded_publisher(
            self.session, msg.consumed_key(w), zenoh.Encoding(msg.MESSAGE_TYPES["consumed"].zenoh_encoding),
            zenoh.CongestionControl.BLOCK, express=True, cache_samples=1) for w in self.worlds}
        self.subs = [self.session.declare_subscriber(f"hnrn/{w}/*/experience", self._on_experience) for w in self.worlds]
        # Declared last: once the worlds see these, the subscribers are in place.
        self.tokens = [self.session.liveliness().declare_token(msg.alive_key(w, "learner")) for w in self.worlds]
        self.started_t = time.monotonic()
        self.updates_at_start = t.agent.updates

    def _on_experience(self, sample) -> None:
        key = str(sample.key_expr)
        try:
            e = msg.decode_experience(sample.payload.to_bytes(), key, obs_dim=self.obs_dim)
            world, robot = key.split("/")[1:3]
            index = msg.robot_index(robot)
        except msg.DecodeError:
            self.rejected += 1
            return
        self.inbox.put((world, index, e))

    def _drain(self) -> None:
        now = time.monotonic()
        while True:
            try:
                world, index, e = self.inbox.get_nowait()
            except queue.Empty:
                return
            if world not in self.pending:
                continue
            self.first_row_t = self.first_row_t or now
            self.last_row_t = now
            self.heard[world] = now
            k = (int(e.episode), int(e.step))
            last = self.consumed[world]
            lead = (int(e.stamp_ns) - (last.stamp_ns if last is not None else -self.dt_ns)) // self.dt_ns
            self.lead_max[world] = max(self.lead_max[world], lead)
            j = self.worlds.index(world)
            self.world_episodes[j] = max(self.world_episodes[j], k[0] + 1)
            if k in self.released[world]:
                # its step already went to the trainer: learned from all the same
                self.late_rows += e.rows
                self.ready.append((world, k, [e]))
                continue
            self.pending[world].setdefault(k, {})[index] = e
            top = self.top[world]
            if top is None or k > top:
                if top is not None:
                    self._release_below(world, top)
                self.top[world] = k

    def _release_below(self, world: str, bound) -> None:
        pend = self.pending[world]
        for k in sorted(k for k in pend if bound is None or k < bound):
            rows = pend.pop(k)
            self.ready.append((world, k, [rows[i] for i in sorted(rows)]))
            done = self.released[world]
            done.add(k)
            if len(done) > 4096:  # only recent steps can still see late rows
                for old in sorted(done)[:2048]:
                    done.discard(old)

    def _release(self, now: float) -> None:
        for w in self.worlds:
            if self.pending[w] and now - self.heard[w] > self.quiet_s:
                self._release_below(w, None)
