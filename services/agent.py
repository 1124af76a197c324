"""The agent service: one process per robot, running the same policy object as in-process.

It subscribes to its own `state` only (one message per step: pose, velocity, target, status and
the scan), builds a one-robot `Observation`, calls `policy.act`, and answers with `cmd_vel` for
step k (nothing for the episode's final observation). With `learn`, it turns consecutive observations into transitions
(actor input, the DDPG action actually used, collision reward, next input, terminated vs
truncated) and publishes them in batches on `experience`. Actor weights from the learner are
checked (version, layout, sha256) and swapped in between steps; every command reports the
version it was computed with. Every payload it refuses is counted per kind (`InputGuard`) and
reported on `hnrn/<world>/<robot>/diagnostics` when the counts change (at most once a second).

No torch, no numba: this process imports numpy, zenoh, protobuf and the numpy policy only.
"""

from __future__ import annotations

import dataclasses
import gc
import os
import queue
import sys
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from hnrn_core.config import WorldConfig
from hnrn_core.errors import UserError
from hnrn_core.policies.base import Observation, PolicyBase
from hnrn_core.policies.one_robot import clip_unit
from hnrn_core.policies.numpy_actor import actor_input
from hnrn_core.policies.registry import make_policy
from services import messages as msg
from services.input_guard import InputGuard
from services.transport import (AGENT_HEARTBEAT_S, ZenohConfig, check_zenoh_config, declare_recorded_publisher,
                                inbox_queue, open_session, stop_on_signals, use_agent_runtime)
from services.weights_verify import WeightsGate
from hnrn_core.training.rewards import COLLISION_PENALTY, REWARD_RANGE_M
from hnrn_core.training.transitions import RewardSpec, Transition, goal_distance, noise_at, robot_seed  # noqa: F401  (robot_seed: the agent's own)


@dataclass
class AgentConfig:
    world: str = "w0"
    robot: str = "robot0"
    policy: str = "hnrn"
    """A method of `hnrn_core.policies.registry` (HNRN by default)."""
    policy_options: dict = field(default_factory=dict)
    learn: bool = False
    """Publish transitions on `experience` for the learner."""
    experience_batch: int = 10
    """Transitions per experience message (and always at an episode's end)."""
    reward: dict | None = None
    """The training run's `hnrn_core.training.transitions.RewardSpec` (as a dict): the reward,
    what is terminal and the episode cap of every transition sent. None: the paper's
    collision-only reward, terminal on collision."""
    noise_schedule: list | None = None
    """[start, final, total_updates]: on every swap the exploration noise becomes the schedule's
    value at the new actor's update count (the trainer's linear decay). None: the policy's own."""
    n_beams: int = 360
    diagnostics_every_s: float = 1.0
    """At most one diagnostics report per this long (only when the rejected counts changed)."""
    inline: bool = True
    """Act in the Zenoh callback (saves a thread hand-off per step); False hands each
    observation to the main thread instead."""
    zenoh: ZenohConfig = field(default_factory=ZenohConfig)


ZENOH_THREADS = ("rx", "tx", "app", "net", "acc")
"""Name prefixes (`rx-0`, ...) of the Zenoh runtime's worker threads."""


def zenoh_thread_cpu_ns() -> dict[str, int]:
    """CPU time so far of this process's Zenoh worker threads, per kind (rx, tx, app, net, acc),
    from /proc (empty where there is none): with the step callback's own CPU, the split of what
    an agent costs per step between our code and Zenoh's message plumbing."""
    out: dict[str, int] = {}
    try:
        tasks = os.listdir("/proc/self/task")
    except OSError:
        return out
    for tid in tasks:
        try:
            with open(f"/proc/self/task/{tid}/comm") as f:
                kind = f.read().strip().split("-", 1)[0]
            if kind not in ZENOH_THREADS:
                continue
            with open(f"/proc/self/task/{tid}/schedstat") as f:
                out[kind] = out.get(kind, 0) + int(f.read().split()[0])
        except (OSError, ValueError, IndexError):
            continue
    return out


def command(action: np.ndarray, v_max_mps: float, w_max_rps: float) -> tuple[float, float]:
    """One robot's `to_cmd_vel(action, config)[0]` as two floats, without its three numpy calls
    (an agent pays each call on cold caches): np.clip's result (the value itself unless beyond
    a bound, NaN kept) times the same limits, so the world gets what an in-process roll-out
    would hand it (tests/services/test_agent_command.py)."""
    (v, w), = np.asarray(action, np.float64).tolist()
    return clip_unit(v) * v_max_mps, clip_unit(w) * w_max_rps


def observation(state: msg.RobotState, robot_ids: np.ndarray) -> Observation:
    """One robot's Observation from its state: the (1, ...) arrays an in-process roll-out hands
    the policy for that robot, of the state's float64 values."""
    return Observation(
        scan=state.ranges[None, :], pose=np.array([[state.x, state.y, state.yaw]]),
        velocity=np.array([[state.v_mps, state.w_rps]]), goal=np.array([[state.goal_x, state.goal_y]]),
        radius=np.array([state.radius_m]), active=np.array([state.active]), range_max_m=state.range_max_m,
        robot_ids=robot_ids,
    )


def stop_counting(policy: PolicyBase) -> PolicyBase:
    """The policy without its engagement counts (evaluation bookkeeping: nothing reads them in an
    agent, and counting costs numpy calls every step)."""
    engagement = policy.engagement
    if engagement is not None:
        engagement.counting = False
    return policy


def check_config(config: AgentConfig):
    """Everything that can be wrong with an agent's config, before any session is opened;
    returns the policy (its weights loaded and checked)."""
    check_zenoh_config(config.zenoh)
    try:
        msg.robot_index(config.robot)
    except msg.DecodeError:
        raise UserError(f"--robot {config.robot!r} is not a robot id: use robot0, robot1, ...") from None
    if config.experience_batch < 1:
        raise UserError(f"--experience-batch must be >= 1, got {config.experience_batch}")
    if config.n_beams < 1 or not config.diagnostics_every_s > 0:
        raise UserError("n_beams must be >= 1 and diagnostics_every_s positive")
    if not isinstance(config.policy_options, dict):
        raise UserError(f"--policy-options must be a JSON object, got {config.policy_options!r}")
    if config.reward is not None:
        try:
            RewardSpec.from_dict(config.reward)
        except (TypeError, ValueError) as exc:
            raise UserError(f"--reward {config.reward!r}: {exc}") from None
    if config.noise_schedule is not None and (len(config.noise_schedule) != 3 or config.noise_schedule[2] < 1):
        raise UserError(f"--noise-schedule takes START,FINAL,UPDATES, got {config.noise_schedule!r}")
    return make_policy(config.policy, **config.policy_options)


class Agent:
    def __init__(self, config: AgentConfig, session, stop, policy: PolicyBase, wake: threading.Event | None = None,
                 bulk_session=None):
        """`config` as `check_config` passed it, `policy` the one it loaded; `wake` is set on a
        stop as well (`stop_on_signals(also=wake)`): the main thread sleeps on it. `session`
        carries each step (state in, command out: `main` opens it low-latency), `bulk_session`
        the large messages (actor weights in, experience out; default `session`)."""
        self.cfg = config
        self.session = session
        self.bulk_session = session if bulk_session is None else bulk_session
        self.stop = stop
        self.index = msg.robot_index(config.robot)
        self.world_config = WorldConfig()
        self._v_max, self._w_max = float(self.world_config.v_max_mps), float(self.world_config.w_max_rps)
        self._robot_ids = np.array([self.index])
        self._robot_ids.setflags(write=False)  # the same every step: made once
        self.policy = policy
        self._reward = RewardSpec.from_dict(config.reward) if config.reward is not None else RewardSpec(
            variant="hnrn", collision_penalty=COLLISION_PENALTY, reward_range_m=REWARD_RANGE_M, episode_steps=None)
        stop_counting(policy)
        self.inbox: queue.Queue = inbox_queue()
        self._lock = threading.Lock()
        self._wake = wake if wake is not None else threading.Event()
        """Set by every rejection (and by a stop): the only reasons for the main thread to wake."""
        self._poll_stop_s = None if wake is not None else config.diagnostics_every_s
        """Without a `wake` that a stop sets, `run` looks at `stop` once per period (as before)."""
        self.guard = InputGuard(f"agent {config.robot}", on_reject=self._wake.set)
        actor = self.policy.actor
        self.gate = WeightsGate(reference=None if actor is None else actor.params, version=None)
        self.weight_version = int(self.policy.actor_version)
        self._weights = None  # latest ActorWeights message, swapped in between steps
        self.episode = -1
        self.steps_answered = 0
        self._last_key: tuple[int, int] | None = None
        self._last_step = -1
        self._prev = None  # (actor input, action, state) of the last step, for experience
        self._rows: list[Transition] = []  # one robot's steps, each a row
        self._reported_total, self._reported_at = 0, -float("inf")
        self._cpu_at_first: float | None = None  # process CPU time at the first observation
        self._zenoh_at_first: dict[str, int] = {}  # Zenoh threads' CPU then (zenoh_thread_cpu_ns)
        self._step_cpu_ns = 0  # CPU of the state callbacks (decode, act, encode, put; inline): what 32 agents queue for
        self._last_stamp = (0, 0, 0)  # (stamp_ns, step, episode) of the last observation
        self._declare()

    def _declare(self) -> None:
        import zenoh

        w, r = self.cfg.world, self.cfg.robot
        block = zenoh.CongestionControl.BLOCK
        # Both streams are recorded, so both are sequenced (see `declare_recorded_publisher`: the
        # recorder's AdvancedSubscriber orders unsequenced samples by router timestamp and drops
        # the "late" ones); commands are small, a batch of experience is not (a short cache).
        self.cmd_pub = declare_recorded_publisher(
            self.session, msg.robot_key(w, r, "cmd_vel"), zenoh.Encoding(msg.MESSAGE_TYPES["cmd_vel"].zenoh_encoding),
            block, express=True, heartbeat_s=AGENT_HEARTBEAT_S)
        # Only a learning agent has experience to send (a recorded publisher costs a heartbeat
        # timer even when silent: two cold wake-ups a second).
        self.exp_pub = declare_recorded_publisher(
            self.bulk_session, msg.robot_key(w, r, "experience"),
            zenoh.Encoding(msg.MESSAGE_TYPES["experience"].zenoh_encoding), block, cache_samples=4,
            heartbeat_s=AGENT_HEARTBEAT_S) \
            if self.cfg.learn else None
        # Rejected input, counted per kind, reported where a monitor (and the recording) sees it.
        self.diag_pub = declare_recorded_publisher(
            self.session, msg.robot_key(w, r, "diagnostics"),
            zenoh.Encoding(msg.MESSAGE_TYPES["diagnostics"].zenoh_encoding), block, cache_samples=1,
            heartbeat_s=AGENT_HEARTBEAT_S)
        self._state_key = msg.robot_key(w, r, "state")
        # The weights' subscriber first: it is on the other link, whose order Zenoh does not tie
        # to this one's (a version missed at the very start is superseded by the learner's next).
        actor_sub = self.bulk_session.declare_subscriber(msg.actor_key(w), self._on_actor)
        self.subs = [self.session.declare_subscriber(self._state_key, self._on_state), actor_sub]
        # Declared last, on the link the states come by: once the world sees the token, the state
        # subscriber is in place.
        self.token = self.session.liveliness().declare_token(msg.alive_key(w, r))

    # The state callback decodes and acts at once (inline) or hands over to the main thread.
    def _on_state(self, sample) -> None:
        t0 = time.thread_time_ns()
        key = self._state_key  # the subscription's exact key (no wildcard): what every sample carries
        try:
            s = msg.decode_state(sample.payload.to_bytes(), key, robot=self.cfg.robot, n_beams=self.cfg.n_beams)
        except msg.DecodeError as exc:
            self.guard.reject(exc.reason, key, exc.detail)
            return
        self.guard.ok()
        if self.cfg.inline:
            with self._lock:  # held for one policy step (~0.1 ms), never waiting on anything else
                self._step(s)
            self._step_cpu_ns += time.thread_time_ns() - t0
        else:
            self.inbox.put(s)

    def _on_actor(self, sample) -> None:
        key = str(sample.key_expr)
        try:
            w = msg.decode_actor(sample.payload.to_bytes(), key)
        except msg.DecodeError as exc:
            self.guard.reject(exc.reason, key, exc.detail)
            return
        if not self.policy.takes_actor_updates:
            return
        # Checked on arrival (one subscriber: callbacks in sequence), so every bad update is
        # counted, not only the last before a step; the newest good one waits for the swap.
        problem = self.gate.offer(w.params, w.version, w.sha256)
        if problem is not None:
            self.guard.reject("weights", key, problem)
            return
        self._weights = w

    # -- main thread ---------------------------------------------------------------------
    def _maybe_swap_weights(self) -> None:
        w, self._weights = self._weights, None
        if w is None:
            return
        self.policy.set_actor_params(w.params, w.version)
        self.weight_version = int(w.version)
        if self.cfg.noise_schedule is not None:
            start, final, total = self.cfg.noise_schedule
            self.policy.exploration_noise = noise_at(start, final, w.updates, total)

    def _step(self, state: msg.RobotState) -> None:
        """One observation in, one command out (a repeated observation is ignored; a step going
        back is a restarted world, which `_act` handles)."""
        key = (state.episode, state.step)
        if key == self._last_key:
            return
        self._last_key = key
        self._act(state)

    def _act(self, state: msg.RobotState) -> None:
        self._last_stamp = (state.stamp_ns, state.step, state.episode)
        if self._cpu_at_first is None:
            self._cpu_at_first = time.process_time()
            self._zenoh_at_first = zenoh_thread_cpu_ns()
        if state.episode == self.episode and state.step < self._last_step:
            # The step went back within an episode: a restarted world. Start over as for a new
            # episode (filters reset, no transition across the two worlds).
            self.episode = -1
        self._last_step = state.step
        if state.episode != self.episode:
            self._flush_experience(state)
            self.episode = state.episode
            self.policy.reset(1, robot_seed(state.seed, self.index))
            self._prev = None
        self._maybe_swap_weights()
        obs = observation(state, self._robot_ids)
        if self.cfg.learn:
            self._record(state, obs)
        if state.final:
            self._flush_experience(state)
            return
        t0 = time.perf_counter_ns()
        if state.active:
            action = self.policy.act(obs)
            v_mps, w_rps = command(action, self._v_max, self._w_max)
        else:
            # A robot that arrived or collided stays where it is (the world ignores its command):
            # the answer is (0, 0) without running the policy, whose memory of a finished robot
            # nothing reads. Why: in a 32-robot run most robots finish early and keep answering
            # every step, and the policy is most of an agent's CPU per step on 2 cores.
            action, v_mps, w_rps = None, 0.0, 0.0
        compute_us = (time.perf_counter_ns() - t0) // 1000
        self.cmd_pub.put(msg.encode_cmd_vel_values(state.stamp_ns, state.step, state.episode, self.cfg.robot,
                                                   v_mps, w_rps, self.weight_version, compute_us),
                         attachment=msg.encode_attachment(state.stamp_ns, state.step, state.episode))
        self.steps_answered += 1
        if self.cfg.learn and state.active:
            self._prev = (self._actor_input(obs), self._collision_action(action), state)

    # -- experience ----------------------------------------------------------------------
    def _actor_input(self, obs: Observation) -> np.ndarray:
        x = self.policy.last_actor_input
        if x is None:  # no actor ran: the scan input
            x = actor_input(obs.scan, obs.range_max_m)
        return np.asarray(x, np.float32).reshape(-1)

    def _collision_action(self, action: np.ndarray) -> np.ndarray:
        a = self.policy.last_collision_action
        return np.asarray(action if a is None else a, np.float32).reshape(-1)

    def _record(self, state: msg.RobotState, obs: Observation) -> None:
        if self._prev is None:
            return
        x0, a0, prev = self._prev
        self._prev = None
        x1 = self.policy.peek_actor_input(obs).reshape(-1)
        collided = np.array([state.status == msg.STATUS_COLLIDED])
        arrived = np.array([state.status == msg.STATUS_ARRIVED])
        # the in-process sampler's arithmetic, on the same float64 values (hnrn_core/training/samplers.py)
        d_prev = goal_distance(np.array([[prev.x, prev.y, prev.yaw]]), np.array([[prev.goal_x, prev.goal_y]]))
        r, terminated = self._reward(d_prev, goal_distance(obs.pose, obs.goal), arrived, collided,
                                     np.array([state.w_rps]), obs.scan, obs.range_max_m)
        terminated = bool(terminated[0])
        cap = self._reward.episode_steps
        ends = state.status != msg.STATUS_ACTIVE or state.final or (cap is not None and state.step % cap == 0)
        self._rows.append(Transition(x0, a0, float(r[0]), x1, terminated, not terminated and ends))
        if len(self._rows) >= self.cfg.experience_batch:
            self._flush_experience(state)

    def _flush_experience(self, state: msg.RobotState) -> None:
        if not self._rows:
            return
        rows, self._rows = self._rows, []
        e = msg.Experience(
            state.stamp_ns, state.step, state.episode, self.cfg.robot, self.cfg.world, self.weight_version,
            obs=np.stack([r.obs for r in rows]), action=np.stack([r.action for r in rows]),
            reward=np.array([r.reward for r in rows], np.float32), next_obs=np.stack([r.next_obs for r in rows]),
            terminated=np.array([r.terminated for r in rows]), truncated=np.array([r.truncated for r in rows]))
        self.exp_pub.put(msg.encode_experience(e), attachment=msg.encode_attachment(state.stamp_ns, state.step, state.episode))

    # -- diagnostics ---------------------------------------------------------------------
    def report(self, force: bool = False) -> bool:
        """Publish the rejected-input counts on `diagnostics` when they changed (and at most once
        per `diagnostics_every_s`), or now with `force`; True when a report went out."""
        snap = self.guard.snapshot()
        now = time.monotonic()
        total = snap["rejected_total"]
        if not force and (total == self._reported_total or now - self._reported_at < self.cfg.diagnostics_every_s):
            return False
        self._reported_total, self._reported_at = total, now
        stamp, step, episode = self._last_stamp
        self.diag_pub.put(msg.encode_diagnostics(msg.Diagnostics(
            stamp, self.cfg.robot, snap["service"], snap["accepted"], snap["rejected"], self.weight_version,
            self.steps_answered, time.time_ns())), attachment=msg.encode_attachment(stamp, step, episode))
        return True

    def run(self) -> None:
        while not self.stop.is_set():
            if self.cfg.inline:
                # Nothing to do until input is rejected (or a stop): no periodic wake-ups (each is
                # a cold ~0.2 ms of CPU, 32 agents on 2 cores). A burst of rejections within one
                # diagnostics period gives one report, at the period's end, with all its counts.
                self._wake.wait(self._poll_stop_s)
                self._wake.clear()
                rest = self._reported_at + self.cfg.diagnostics_every_s - time.monotonic()
                if self.stop.is_set() or (rest > 0 and self.stop.wait(rest)):
                    break
                self.report()
                continue
            self.report()
            try:
                state = self.inbox.get(timeout=0.2)
            except queue.Empty:
                continue
            self._step(state)


CRASH_AT_START_ENV = "HNRN_TEST_AGENT_CRASH_AT_START"
"""Test hook: comma-separated robot ids whose agent exits with code 70 at start-up, every time
(how the supervisor's restart budget is exercised with a real process)."""


def main(config: AgentConfig) -> int:
    if config.robot in os.environ.get(CRASH_AT_START_ENV, "").split(","):
        print(f"agent {config.robot}: exiting at start-up ({CRASH_AT_START_ENV} names it)", file=sys.stderr, flush=True)
        return 70
    policy = check_config(config)
    wake = threading.Event()
    stop = stop_on_signals(also=wake)
    use_agent_runtime()
    # Two sessions: each step's messages over a low-latency link (written by the thread that acts,
    # no tx thread to wake: 32 agents on 2 cores, Zenoh's threads 172-180 -> 124-135 us per step), the actor
    # weights and experience, too large for it, over an ordinary one.
    hot = dataclasses.replace(config.zenoh, lowlatency=True)
    with open_session(hot) as session, open_session(config.zenoh) as bulk_session:
        agent = Agent(config, session, stop, policy, wake, bulk_session)
        # Everything loaded so far (numpy, protobuf, zenoh, the policy) lives to the end: move it
        # out of the collector's sight, so a step's garbage never triggers a full scan of it.
        gc.collect()
        gc.freeze()
        agent.run()
        # No step may publish on a closing session ("callback error: session closed" at exit):
        # stop the callbacks, then let one still acting finish (it holds the lock).
        for sub in agent.subs:
            sub.undeclare()
        with agent._lock:
            pass
        if agent.guard.snapshot()["rejected_total"]:
            agent.report(force=True)  # the final counts, as the log line below says them
    if agent._cpu_at_first is not None and agent.steps_answered > 1:
        # what one step costs this process in all (Zenoh's threads included): 32 agents on 2
        # cores wait for each other's share of it
        per_step = (time.process_time() - agent._cpu_at_first) / agent.steps_answered
        in_step = f" ({agent._step_cpu_ns / agent.steps_answered / 1e3:.0f} us in the step callback)" if config.inline else ""
        print(f"agent {config.robot}: {agent.steps_answered} steps, {per_step * 1e6:.0f} us CPU per step{in_step}",
              file=sys.stderr)
        now = zenoh_thread_cpu_ns()
        parts = {k: (now[k] - agent._zenoh_at_first.get(k, 0)) / agent.steps_answered / 1e3 for k in now}
        if parts:
            detail = ", ".join(f"{k} {v:.0f}" for k, v in sorted(parts.items()))
            print(f"agent {config.robot}: zenoh threads {sum(parts.values()):.0f} us per step ({detail})", file=sys.stderr)
    rejected = agent.guard.snapshot()["rejected"]
    if rejected:
        print(f"agent {config.robot}: rejected input {rejected}", file=sys.stderr)
    return 0
