"""The one Zenoh observer of a running fleet: the launcher's progress and start-up time, the soak's
ledger of what was published, the fault tests' view of behaviour.

A client session subscribes, per world, to what its user asks for (liveliness always; the clock,
events, states, commands, actor weights, experience, diagnostics on request), each into a
Rust-side FIFO that one thread per subscription reads with a blocking `recv()`: Zenoh's
receive thread never waits for this process's GIL, and the process wakes only when a sample
comes (no polling: the clock arrives every tick, inside the window in which the agents answer).
Decoded messages land in `Seen` under `lock`; a malformed one is counted in `Seen.malformed`.

`publish_event` puts an event of the supervising process (a death, a restart) on the world's
events key through a cached, sequenced publisher, so the recorder keeps it like the world's own.
"""

from __future__ import annotations

import threading
import time
from collections import Counter
from dataclasses import dataclass, field


@dataclass
class Seen:
    events: list = field(default_factory=list)  # (monotonic s, Event)
    event_worlds: list = field(default_factory=list)  # the world of each of `events`
    states: dict = field(default_factory=dict)  # robot -> list of (monotonic s, RobotState)
    cmds: dict = field(default_factory=dict)  # robot -> list of (monotonic s, CmdVel)
    clock: list = field(default_factory=list)  # (monotonic s, Clock), every world
    last_clock: dict = field(default_factory=dict)  # world -> Clock
    last_stamp: dict = field(default_factory=dict)
    """world -> (stamp_ns, step, episode) of the latest clock tick or event seen."""
    actors: list = field(default_factory=list)  # (monotonic s, version)
    diagnostics: dict = field(default_factory=dict)  # robot -> list of (monotonic s, Diagnostics)
    experience_msgs: int = 0
    ticks: dict = field(default_factory=dict)
    """clock stamp_ns -> (step, final, the world's wall ns when it published the tick)."""
    counted: Counter = field(default_factory=Counter)
    """(key, stamp_ns) of every event and cmd_vel message received (the soak's ledger)."""
    sent_at: dict = field(default_factory=dict)
    """(key, stamp_ns) -> when the first such message was published (monotonic s, sender's stamp)."""
    live: set = field(default_factory=set)  # (world, who) holding a liveliness token
    all_live_at: float | None = None
    malformed: Counter = field(default_factory=Counter)  # topic -> messages that did not decode


class FleetObserver:
    def __init__(self, endpoint: str, worlds=("w0",), *, clock: bool = True, events: bool = True, states: bool = False,
                 cmds: bool = False, actors: bool = False, experience: bool = False, diagnostics: bool = False,
                 expected_live: set | None = None):
        """`expected_live`: the (world, who) tokens whose joint presence sets `all_live_at`."""
        import zenoh

        from services import messages as msg
        from services.transport import ZenohConfig, open_session

        self.zenoh = zenoh
        self.msg = msg
        self.worlds = list(worlds)
        self.seen = Seen()
        self.lock = threading.Lock()
        self.expected_live = set(expected_live or ())
        self.wall_to_mono = time.monotonic() - time.time()
        self.session = open_session(ZenohConfig(mode="client", connect=[endpoint]))
        self._pubs: dict = {}
        self._threads: list[threading.Thread] = []
        self.subs = []
        fifo = zenoh.handlers.FifoChannel(1 << 16)
        self._start(self.session.liveliness().declare_subscriber("hnrn/*/*/alive", fifo, history=True), self._alive)
        for w in self.worlds:
            keys = [(clock, msg.world_key(w, "clock")), (events, msg.world_key(w, "events")),
                    (states, f"hnrn/{w}/*/state"), (cmds, f"hnrn/{w}/*/cmd_vel"), (actors, msg.actor_key(w)),
                    (experience, f"hnrn/{w}/*/experience"), (diagnostics, f"hnrn/{w}/*/diagnostics")]
            for wanted, key in keys:
                if wanted:
                    self._start(self.session.declare_subscriber(key, zenoh.handlers.FifoChannel(1 << 16)), self._take)

    def _start(self, sub, handle) -> None:
        self.subs.append(sub)
        t = threading.Thread(target=self._read, args=(sub, handle), daemon=True, name="fleet-observer")
        t.start()
        self._threads.append(t)

    def _read(self, sub, handle) -> None:
        while True:
            try:
                sample = sub.recv()
            except Exception:  # undeclared: the channel is closed
                return
            try:
                handle(time.monotonic(), sample)
            except Exception as exc:  # never out of this thread: count it
                with self.lock:
                    self.seen.malformed[type(exc).__name__] += 1

    def _alive(self, t: float, sample) -> None:
        parts = str(sample.key_expr).split("/")
        who = (parts[1], parts[2])
        with self.lock:
            if sample.kind == self.zenoh.SampleKind.PUT:
                self.seen.live.add(who)
                if self.seen.all_live_at is None and self.expected_live and self.expected_live <= self.seen.live:
                    self.seen.all_live_at = t
            else:
                self.seen.live.discard(who)

    def _take(self, t: float, sample) -> None:
        msg = self.msg
        key = str(sample.key_expr)
        parts = key.split("/")
        world, topic = parts[1], parts[-1]
        data = sample.payload.to_bytes()
        s = self.seen
        try:
            if topic == "clock":
                c = msg.decode_clock(data, key)
                with self.lock:
                    s.clock.append((t, c))
                    s.last_clock[world] = c
                    self._stamp(world, c)
                    s.ticks[c.stamp_ns] = (c.step, c.done, c.wall_ns)
                return
            if topic == "events":
                e = msg.decode_event(data, key)
                with self.lock:
                    s.events.append((t, e))
                    s.event_worlds.append(world)
                    self._stamp(world, e)
            elif topic == "cmd_vel":
                c = msg.decode_cmd_vel(data, key)
                with self.lock:
                    s.cmds.setdefault(c.robot, []).append((t, c))
            elif topic == "state":
                st = msg.decode_state(data, key)
                with self.lock:
                    s.states.setdefault(st.robot, []).append((t, st))
                return
            elif topic == "actor":
                a = msg.decode_actor(data, key)
                with self.lock:
                    s.actors.append((t, a.version))
                return
            elif topic == "diagnostics":
                d = msg.decode_diagnostics(data, key)
                with self.lock:
                    s.diagnostics.setdefault(d.robot, []).append((t, d))
                return
            elif topic == "experience":
                with self.lock:
                    s.experience_msgs += 1
                return
        except msg.DecodeError:
            with self.lock:
                s.malformed[topic] += 1
            return
        att = msg.decode_attachment(sample.attachment.to_bytes() if sample.attachment is not None else None)
        if att is not None:  # events and commands: the soak's ledger counts them by (key, stamp)
            # when it was published (the sender's own timestamp: every session stamps its samples),
            # not when this process got round to it: a message is classed by when it left
            ts = sample.timestamp
            sent = ts.get_time().timestamp() + self.wall_to_mono if ts is not None else t
            with self.lock:
                s.counted[(key, att[0])] += 1
                s.sent_at.setdefault((key, att[0]), sent)

    def _stamp(self, world: str, m) -> None:
        if m.stamp_ns >= self.seen.last_stamp.get(world, (-1,))[0]:
            self.seen.last_stamp[world] = (m.stamp_ns, m.step, m.episode)

    # -- queries -----------------------------------------------------------------------------
    def events(self, kind: str | None = None, world: str | None = None) -> list:
        """(monotonic s, Event) of every event seen, of one kind / world when given."""
        with self.lock:
            return [(t, e) for (t, e), w in zip(self.seen.events, self.seen.event_worlds)
                    if (kind is None or e.kind == kind) and (world is None or w == world)]

    def live(self, world: str, who: str) -> bool:
        with self.lock:
            return (world, who) in self.seen.live

    def live_tokens(self, key: str = "hnrn/**") -> set[str]:
        """Liveliness tokens present now (a liveliness query through the router)."""
        return {str(r.ok.key_expr) for r in self.session.liveliness().get(key, timeout=2.0) if r.ok is not None}

    def wait_for(self, predicate, timeout_s: float, what: str) -> None:
        """Until `predicate(seen)` holds (checked under the lock), else TimeoutError naming `what`."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self.lock:
                if predicate(self.seen):
                    return
            time.sleep(0.02)
        raise TimeoutError(f"gave up after {timeout_s:g} s waiting for {what}")

    # -- publishing --------------------------------------------------------------------------
    def publish_event(self, world: str, kind: str, robot: str = "", detail: dict | None = None) -> None:
        """An event of the supervising process on `hnrn/<world>/events`, stamped with the world's
        latest clock tick or event seen (so it sits at the right time in a recording; 0 before)."""
        import zenoh

        from services.transport import declare_recorded_publisher

        msg = self.msg
        with self.lock:
            stamp, step, episode = self.seen.last_stamp.get(world, (0, 0, 0))
        pub = self._pubs.get(world)
        if pub is None:
            pub = self._pubs[world] = declare_recorded_publisher(
                self.session, msg.world_key(world, "events"), zenoh.Encoding(msg.MESSAGE_TYPES["events"].zenoh_encoding),
                zenoh.CongestionControl.BLOCK)
        pub.put(msg.encode_event(msg.Event(stamp, step, episode, kind, robot, detail or {})),
                attachment=msg.encode_attachment(stamp, step, episode))

    def close(self) -> None:
        if self.session.is_closed():
            return
        for p in self._pubs.values():
            p.undeclare()
        # Closing the session ends every blocking recv() (undeclaring a subscriber while its
        # thread is inside recv() is refused: "Already borrowed").
        self.session.close()
        for t in self._threads:
            t.join(5.0)

    def __enter__(self) -> "FleetObserver":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
