"""The world service: owns the simulation and the clock, steps `hnrn_core` World over Zenoh.

Per step k it publishes, for every robot, `state` (exact pose, velocity, target, status and the
scan: the agent's one message per step), and for Foxglove and the recorder `scan`
(foxglove.LaserScan), `pose` and `goal`, then `clock` and the `scene`; it collects each robot's `cmd_vel` for
step k and calls `World.step` exactly as `hnrn_core.rollout.run_episode` does, so a lockstep run
equals the in-process episode. Modes:

- lockstep: step k happens once every live robot's command for step k has arrived (or after
  `lockstep_timeout_s`, the late robots standing still): as fast as the slowest agent, deterministic.
- realtime: a `period_s` tick; each robot gets its latest command, or a stop if that command is
  older than `stale_s` (the watchdog).

A training fleet's lockstep world can also be paced by its learner (`pace_by_learner`,
services/pacing.py): it publishes a step only while at most `max_lead_steps` ahead of the last
step the learner's trainer took.

Agents hold liveliness tokens (`hnrn/<world>/<robot>/alive`): the world waits for all of them
before step 0, marks a robot lost (stopped, an obstacle) when its token goes away during an
episode, and lets it drive again when a restarted agent rejoins.
"""

from __future__ import annotations

import json
import queue
import sys
import time
from array import array
from collections import deque
from dataclasses import asdict

import numpy as np

from hnrn_core.config import WorldConfig
from hnrn_core.errors import UserError
from hnrn_core.metrics import episode_metrics
from hnrn_core.rollout import EVAL_CAP_S
from hnrn_core.scenarios import make_scenario
from hnrn_core.scenarios.cycle import cycle_layout, cycle_robots, parse_cycle, with_absent
from services import messages as msg
from services.input_guard import InputGuard
from services.pacing import LearnerGone, Pacer
from services.world_status import collision_detail, robot_status
from services.transport import HEARTBEAT_S, declare_recorded_publisher, inbox_queue, now_ns, open_session, stop_on_signals
from services.world_config import WorldServiceConfig, check_config, make_world, tick_topics

WARMUP_STEPS = 10
"""Latency and step-rate figures leave out each episode's first steps (first policy calls)."""


class WorldService:
    """One world on the network. `run()` returns the list of episode results."""

    def __init__(self, config: WorldServiceConfig, session, stop):
        if config.mode not in ("lockstep", "realtime"):
            raise UserError(f"unknown mode {config.mode!r}: use lockstep or realtime")
        self.cfg = config
        self.session = session
        self.stop = stop
        self.world_config = WorldConfig()
        self.layouts = parse_cycle(config.scenario)
        """The layouts episode e takes in turn (hnrn_core/scenarios/cycle.py): one, or a training cycle."""
        self.n = cycle_robots(self.layouts) if len(self.layouts) > 1 else make_scenario(self.layouts[0], config.seed).n_robots
        self.present = self.n
        """The robots of the running episode's layout: the first `present`; the others are absent."""
        self.names = [msg.robot_name(i) for i in range(self.n)]
        self.inbox: queue.Queue = inbox_queue()
        # A lockstep world may legitimately run at hundreds of steps/s: one command per step per key.
        self.guard = InputGuard(f"world {config.world}", rate_hz=5000.0, burst=500)
        self.live: set[str] = set()
        self.tick = 0
        self.latencies_ns = array("q")  # 8 bytes a sample: a long run must not grow by Python ints
        self.tick_worst_ns = array("q")
        """Per step, the longest of its latencies: robots answer a tick together on shared cores,
        so a p99 over all samples is set by the few slowest ticks (this shows how few)."""
        self.latency_by_robot = [deque(maxlen=1000) for _ in range(self.n)]
        self.deadline_misses = 0
        self.step_wall_s: list[float] = []
        self._recording = "recorder" in config.wait_for
        self.results: list[dict] = []
        """Finished episodes (kept as they finish: a world that fails still reports them)."""
        self.pacer = (Pacer(config.world, config.max_lead_steps, self.world_config.dt_s)
                      if config.pace_by_learner else None)
        self._declare()

    # -- zenoh wiring ------------------------------------------------------------------------
    def _declare(self) -> None:
        import zenoh

        w = self.cfg.world
        lockstep = self.cfg.mode == "lockstep"
        # Lockstep needs every observation delivered (BLOCK); realtime sensor streams may drop.
        sensor_cc = zenoh.CongestionControl.BLOCK if lockstep else zenoh.CongestionControl.DROP

        def pub(key, topic, cc=sensor_cc):
            enc = zenoh.Encoding(msg.MESSAGE_TYPES[topic].zenoh_encoding)
            # Not express: the ~2N messages of a step leave in a few batches (measured: less CPU in
            # world and router, same or better step rate than one TCP write per message).
            # Every stream is recorded: a cached AdvancedPublisher, so a recorder recovers what a
            # DROP stream lost on its way, or what was published while it was starting.
            return declare_recorded_publisher(self.session, key, enc, cc, express=False,
                                              cache_samples=self.cfg.cache_samples)

        self.pubs = {
            name: {t: pub(msg.robot_key(w, name, t), t) for t in ("state", "scan", "pose", "goal")}
            for name in self.names
        }
        block = zenoh.CongestionControl.BLOCK
        self.clock_pub = pub(msg.world_key(w, "clock"), "clock", block)
        self.events_pub = pub(msg.world_key(w, "events"), "events", block)
        self.scene_pub = pub(msg.world_key(w, "scene"), "scene")
        # Advanced publishers have no matching status: plain publishers that never put tell
        # whether anybody (Foxglove, an observer) listens to the visualisation streams.
        self.viz_probe = self.session.declare_publisher(msg.robot_key(w, self.names[0], "pose"))
        self.scene_probe = self.session.declare_publisher(msg.world_key(w, "scene"))
        # key -> robot index, so a command's callback (32 of them in a row each step) skips parsing its key
        self._cmd_index = {msg.robot_key(w, name, "cmd_vel"): i for i, name in enumerate(self.names)}
        self.cmd_sub = self.session.declare_subscriber(f"hnrn/{w}/*/cmd_vel", self._on_cmd)
        self.alive_sub = self.session.liveliness().declare_subscriber(f"hnrn/{w}/*/alive", self._on_alive, history=True)
        if self.pacer is not None:
            self.consumed_sub = self.session.declare_subscriber(msg.consumed_key(w), self._on_consumed)

    def _on_cmd(self, sample) -> None:
        recv = now_ns()
        key = str(sample.key_expr)
        try:
            index = self._cmd_index.get(key)
            if index is None:  # not one of our robots' keys: say why
                robot = key.split("/")[2]
                index = msg.robot_index(robot)
                if index >= self.n:
                    raise msg.DecodeError("unknown_robot", f"{robot} is not in this {self.n}-robot world", key)
            cmd = msg.decode_cmd_vel(sample.payload.to_bytes(), key, robot=self.names[index])
        except msg.DecodeError as exc:
            # Only rejected input spends a key's flood allowance (over it, it is counted as "flood"):
            # a burst of garbage on robot A's key must not crowd out A's own valid commands, since
            # a sample does not say who sent it (keeping strangers off a key is the ACL's job).
            if self.guard.admit(key):
                self.guard.reject(exc.reason, key, exc.detail)
            return
        self.guard.ok()
        self.inbox.put(("cmd", index, cmd, recv))

    def _on_alive(self, sample) -> None:
        import zenoh

        who = str(sample.key_expr).split("/")[2]
        if who == "learner" and self.pacer is not None:
            self.pacer.set_learner(sample.kind == zenoh.SampleKind.PUT)  # a waiting world must hear it at once
        self.inbox.put(("alive" if sample.kind == zenoh.SampleKind.PUT else "gone", who, None, now_ns()))

    def _on_consumed(self, sample) -> None:
        key = str(sample.key_expr)
        try:
            self.pacer.on_consumed(sample.payload.to_bytes(), key)
        except msg.DecodeError as exc:
            if self.guard.admit(key):
                self.guard.reject(exc.reason, key, exc.detail)

    def _pace(self, step: int, episode: int) -> None:
        """Wait until the learner lets this tick out (a paced world), or end with a `lost` event."""
        if self.pacer is None:
            return
        try:
            self.pacer.wait(self.tick, self.stop)
        except LearnerGone as exc:
            self._event("lost", step, episode, "", {"peer": "learner", "reason": str(exc)})
            raise

    def _report_rejected(self, step: int, episode: int, every_s: float = 1.0) -> None:
        """The diagnostics report: a `rejected` event with the counts per kind, when they changed
        (at most once per `every_s`), so a monitor or the recording sees bad input as it comes."""
        now = time.monotonic()
        total = sum(self.guard.rejected.values())
        if total != getattr(self, "_reported_total", 0) and now - getattr(self, "_reported_at", 0.0) >= every_s:
            self._reported_total, self._reported_at = total, now
            self._event("rejected", step, episode, "", self.guard.snapshot())

    def _event(self, kind: str, step: int, episode: int, robot: str = "", detail: dict | None = None) -> None:
        stamp = msg.stamp_ns(self.tick, self.world_config.dt_s)
        self.events_pub.put(msg.encode_event(msg.Event(stamp, step, episode, kind, robot, detail or {})),
                            attachment=msg.encode_attachment(stamp, step, episode))

    # -- inbox -------------------------------------------------------------------------------
    def _handle(self, item, world, episode, step, pending: dict) -> None:
        kind, who, payload, recv = item
        if kind == "cmd":
            cmd = payload
            if cmd.episode == episode and cmd.step == step:
                pending[who] = (cmd, recv)
            elif self.cfg.mode == "realtime" and cmd.episode == episode and cmd.step < step:
                pending.setdefault(who, (cmd, recv))
            return
        if kind == "alive":
            if who not in self.live:
                self.live.add(who)
                if world is not None and who in self.names:
                    i = self.names.index(who)
                    st = world.state
                    if st.lost[i] and not (st.arrived[i] or st.collided[i]) and i < self.present:
                        st.lost[i] = False  # a restarted agent takes its robot back
                        st.done_step[i] = -1
                    self._event("joined", step, episode, who)
        elif kind == "gone":
            self.live.discard(who)
            if world is not None and who in self.names:
                i = self.names.index(who)
                if not world.state.done[i]:
                    world.mark_lost(i)
                    self._event("lost", step, episode, who, {"reason": "liveliness token gone"})

    def _drain(self, world, episode, step, pending, timeout: float | None) -> bool:
        """Handle one inbox item (waiting up to `timeout`); False when nothing came."""
        try:
            item = self.inbox.get(timeout=timeout) if timeout else self.inbox.get_nowait()
        except queue.Empty:
            return False
        self._handle(item, world, episode, step, pending)
        return True

    def _wait_startup(self) -> None:
        wanted = set(self.names) | set(self.cfg.wait_for)
        deadline = time.monotonic() + self.cfg.startup_timeout_s
        while not wanted <= self.live:
            if self.stop.is_set():
                return
            if time.monotonic() > deadline:
                missing = sorted(wanted - self.live, key=lambda s: (len(s), s))
                if (self.cfg.start_without_missing and set(self.cfg.wait_for) <= self.live
                        and set(self.names) & self.live):
                    print(f"world {self.cfg.world}: starting without {', '.join(missing[:8])}"
                          f"{' ...' if len(missing) > 8 else ''} (not live after {self.cfg.startup_timeout_s:g} s): "
                          f"lost until their agents come", file=sys.stderr, flush=True)
                    return
                raise UserError(f"world {self.cfg.world}: {len(missing)} participants not live after "
                                f"{self.cfg.startup_timeout_s:g} s: {', '.join(missing[:8])}"
                                f"{' ...' if len(missing) > 8 else ''} (start the agents / recorder)")
            self._drain(None, -1, -1, {}, 0.05)

    # -- one step's publications -------------------------------------------------------------
    def _publish(self, world, episode: int, step: int, seed: int, final: bool) -> np.ndarray:
        """Publish step k; returns when each robot's scan went out (wall ns), for the latency figure."""
        cfg = self.world_config
        st = world.state
        stamp = msg.stamp_ns(self.tick, cfg.dt_s)
        att = msg.encode_attachment(stamp, step, episode)
        scans = world.scans()
        status = robot_status(st)
        rmax = cfg.lidar.range_max_m
        pose = st.pose()
        sent = np.zeros(self.n, dtype=np.int64)
        # scan / pose / goal / scene are for the recorder and Foxglove: skipped when nobody listens.
        # Both asked before the first state goes out: a matching query walks Zenoh's key tree
        # (~0.1 ms), which after the states would take CPU from the agents answering them.
        viz = self._recording or self.viz_probe.matching_status.matching
        robot_topics, world_topics = tick_topics(self.cfg, step, final)
        goal_now = viz and "goal" in robot_topics
        scene_now = "scene" in world_topics and (self._recording or self.scene_probe.matching_status.matching)
        # The agents' messages first, so that they compute while the rest goes out. Python floats
        # for the lot at once (tolist), not 11 numpy scalars per robot.
        poses, v, w, goal, radius = pose.tolist(), st.v.tolist(), st.w.tolist(), st.goal.tolist(), st.radius.tolist()
        applied, codes = self._applied.tolist(), status.tolist()
        encode, clock = msg.encode_state_values, time.time_ns
        for i, name in enumerate(self.names):
            x, y, yaw = poses[i]
            self.pubs[name]["state"].put(encode(
                stamp, step, episode, name, x, y, yaw, v[i], w[i], goal[i][0], goal[i][1], radius[i], codes[i], rmax,
                final, seed, applied[i][0], applied[i][1], scans[i]), attachment=att)
            sent[i] = clock()
        if viz:
            for i, name in enumerate(self.names):
                p = self.pubs[name]
                x, y, yaw = float(pose[i, 0]), float(pose[i, 1]), float(pose[i, 2])
                p["scan"].put(msg.encode_scan(stamp, name, scans[i], x, y, yaw), attachment=att)
                p["pose"].put(msg.encode_pose(stamp, x, y, yaw), attachment=att)
                if goal_now:
                    p["goal"].put(msg.encode_pose(stamp, float(st.goal[i, 0]), float(st.goal[i, 1])), attachment=att)
        if scene_now:
            obs = world.scenario.obstacles
            static = step % 50 == 0 or final
            k = self.present  # absent robots are parked out of the arena: not drawn
            self.scene_pub.put(msg.encode_scene(stamp, pose[:k], st.radius[:k], st.goal[:k], status[:k], obs.circles, obs.boxes,
                                                world.scenario.arena_half_m, static), attachment=att)
        self.clock_pub.put(msg.encode_clock(msg.Clock(stamp, step, episode, self.cfg.mode, self.n, len(self.live & set(self.names)),
                                                      final, time.time_ns())), attachment=att)
        return sent

    # -- collecting commands -----------------------------------------------------------------
    def _collect(self, world, episode: int, step: int, sent_ns: np.ndarray, tick_deadline: float) -> np.ndarray:
        pending: dict[int, tuple] = {}
        if self.cfg.mode == "lockstep":
            deadline = time.monotonic() + self.cfg.lockstep_timeout_s
            while not self.stop.is_set():
                expected = {i for i, nm in enumerate(self.names) if nm in self.live and not world.state.lost[i]}
                if expected <= pending.keys():
                    break
                left = deadline - time.monotonic()
                if left <= 0:
                    missing = sorted(expected - pending.keys())
                    self.deadline_misses += len(missing)
                    self._event("deadline_miss", step, episode, "", {"robots": [self.names[i] for i in missing]})
                    break
                self._drain(world, episode, step, pending, min(left, 0.5))
        else:
            # Realtime: nothing is decided before the tick, so sleep to it (waking on a stop only)
            # and handle the tick's inbox in one go. Why: waking for each of 32 commands in a row
            # cost ~0.3 ms of this process's CPU per tick (its Python threads, 32 agents: 3.36 ->
            # 3.08 ms), inside the window the agents answer in, and took the GIL from the
            # callback that stamps their arrival.
            left = tick_deadline - time.monotonic()
            if left > 0:
                self.stop.wait(left)
            for _ in range(self.inbox.qsize()):  # what came by the tick (a flood cannot hold it up)
                self._drain(world, episode, step, pending, None)
            self._last.update({i: v for i, v in pending.items()})
        cmd = np.zeros((self.n, 2))
        now = time.time_ns()
        source = pending if self.cfg.mode == "lockstep" else self._last
        for i, (c, recv) in source.items():
            if self.cfg.mode == "realtime" and (now - recv) > self.cfg.stale_s * 1e9:
                continue  # watchdog: a stale command stops the robot
            cmd[i] = (c.v_mps, c.w_rps)
        if step >= WARMUP_STEPS:
            worst = None
            for i, (c, recv) in pending.items():
                if c.step == step and c.episode == episode:
                    lat = recv - int(sent_ns[i])
                    self.latencies_ns.append(lat)
                    self.latency_by_robot[i].append(lat)
                    worst = lat if worst is None or lat > worst else worst
            if worst is not None:
                self.tick_worst_ns.append(worst)
        if self.cfg.mode == "realtime":
            missed = [i for i in range(self.n) if self.names[i] in self.live and not world.state.done[i]
                      and not (i in pending and pending[i][0].step == step)]
            self.deadline_misses += len(missed)
        return cmd

    # -- episodes ----------------------------------------------------------------------------
    def run_episode(self, episode: int) -> dict:
        cfg = self.cfg
        seed = cfg.seed + episode
        layout = cycle_layout(self.layouts, episode)
        scenario = make_scenario(layout, seed)
        if len(self.layouts) == 1 and scenario.n_robots != self.n:
            raise UserError(f"scenario {cfg.scenario} changed its robot count between seeds")
        self.present = n = scenario.n_robots
        world = make_world(cfg.backend, with_absent(scenario, self.n), self.world_config)
        for i in range(n, self.n):
            world.mark_lost(i)  # absent from this layout: parked out of sight, never moves
        dt = self.world_config.dt_s
        cap = cfg.max_steps if cfg.max_steps is not None else int(round(EVAL_CAP_S / dt))
        start = world.state.pose()[:, :2].copy()
        self._last: dict[int, tuple] = {}
        self._applied = np.zeros((self.n, 2))
        for name in self.names:  # agents that vanished between episodes start lost
            if name not in self.live:
                world.mark_lost(self.names.index(name))
        self._event("episode_start", 0, episode, "", {"scenario": layout, "seed": seed, "n_robots": n,
                    "mode": cfg.mode, "dt_s": dt, "max_steps": cap, "backend": cfg.backend, "world": cfg.world})
        steps = 0
        t0 = time.monotonic()
        stamps = [t0]
        next_tick = time.monotonic()
        while True:
            final = steps >= cap or (cfg.stop_when_done and world.all_done) or self.stop.is_set()
            self._pace(steps, episode)
            sent = self._publish(world, episode, steps, seed, final)
            if final:
                break
            next_tick += cfg.period_s
            t_step = time.monotonic()
            cmd = self._collect(world, episode, steps, sent, next_tick)
            if self.stop.is_set():
                break
            cmd[world.state.done] = 0.0
            self._applied = cmd.copy()
            events = world.step(cmd)
            self.step_wall_s.append(time.monotonic() - t_step)
            steps += 1
            self.tick += 1
            stamps.append(time.monotonic())
            for i in events.arrived:
                self._event("arrived", steps, episode, self.names[i])
            for i in events.collided:
                self._event("collided", steps, episode, self.names[i], collision_detail(world, i, self.names, cmd))
            self._report_rejected(steps, episode)
        wall = time.monotonic() - t0
        st = world.state
        straight = np.hypot(*(st.goal - start).T)
        here = slice(0, n)  # the layout's robots: absent ones count in no metric
        m = episode_metrics(st.arrived[here], st.collided[here], st.done_step[here], st.path_length_m[here],
                            straight[here], dt, self.world_config.v_max_mps, steps)
        warm = WARMUP_STEPS
        steady = (steps - warm) / (stamps[-1] - stamps[warm]) if steps > 2 * warm and stamps[-1] > stamps[warm] else None
        result = {"episode": episode, "scenario": layout, "seed": seed, "steps": steps, "wall_s": wall, "lost": int(st.lost[here].sum()),
                  "steps_per_s_after_10": steady,
                  "metrics": asdict(m), "final_pose": st.pose()[here].tolist()}
        self._event("episode_end", steps, episode, "", {k: v for k, v in result.items() if k != "final_pose"})
        self.tick += 1  # the final observation takes a tick of its own on the clock
        return result

    def run(self) -> list[dict]:
        # Load the compiled laser before the agents wait on us (the first call pays for numba).
        make_world(self.cfg.backend, make_scenario(self.layouts[0], self.cfg.seed), self.world_config).scans()
        self._wait_startup()
        episode = 0
        while not self.stop.is_set() and (self.cfg.episodes == 0 or episode < self.cfg.episodes):
            self.results.append(self.run_episode(episode))
            episode += 1
        return self.results

    def timing(self) -> dict:
        lat = np.frombuffer(self.latencies_ns, dtype=np.int64).astype(float) / 1e6 if self.latencies_ns else np.zeros(0)
        steps = np.array(self.step_wall_s)
        return {
            "latency_ms_p50": float(np.percentile(lat, 50)) if lat.size else None,
            "latency_ms_p99": float(np.percentile(lat, 99)) if lat.size else None,
            "latency_ms_p50_by_robot": [round(float(np.median(np.array(v))) / 1e6, 2) if v else None
                                        for v in self.latency_by_robot],  # over each robot's last 1000 steps
            "latency_ms_worst_per_step": _quantiles_ms(self.tick_worst_ns),
            "deadline_misses": self.deadline_misses,
            "step_wall_ms_p50": float(np.median(steps) * 1e3) if steps.size else None,
            "rejected": self.guard.snapshot()["rejected"],
            "cpu_s": time.process_time(),
            **({"pacing": self.pacer.stats()} if self.pacer is not None else {}),
        }


def _quantiles_ms(samples_ns) -> dict | None:
    """p50 / p90 / max in ms of int ns samples (None without any)."""
    if not samples_ns:
        return None
    ms = np.frombuffer(samples_ns, dtype=np.int64) / 1e6
    return {"p50": float(np.percentile(ms, 50)), "p90": float(np.percentile(ms, 90)), "max": float(ms.max()),
            "steps": int(ms.size)}


def main(config: WorldServiceConfig) -> int:
    check_config(config)
    stop = stop_on_signals()
    # Commands arrive on Zenoh's threads while the main thread encodes: let them have the GIL
    # within 1 ms (default 5 ms), so a command's receipt is not held back by our own publishing.
    sys.setswitchinterval(0.001)
    with open_session(config.zenoh) as session:
        service = WorldService(config, session, stop)
        error = None
        try:
            service.run()
        except Exception as exc:  # still write what we have, with the reason, then fail loudly
            error = f"{type(exc).__name__}: {exc}"
            raise
        finally:
            out = {"world": config.world, "scenario": config.scenario, "mode": config.mode,
                   "episodes": service.results, **service.timing(), **({"error": error} if error else {})}
            if config.result_file:
                with open(config.result_file, "w") as f:
                    json.dump(out, f)
            print(json.dumps({k: v for k, v in out.items() if k != "episodes"}), file=sys.stderr, flush=True)
        if config.mode == "realtime" and service._recording:
            # Realtime streams may drop on the way: keep the caches up past the next heartbeat, so
            # a recorder that lost one of the last samples notices and fetches it before we go.
            time.sleep(3 * HEARTBEAT_S)
    return 0
