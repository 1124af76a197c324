"""The recorder service: every message on `hnrn/**` into one MCAP file, as it came off the wire.

Channel topic = the Zenoh key; schema = the key's message type (`messages.message_type_for_key`,
protobuf FileDescriptorSet, Foxglove well-known where one fits); log_time = wall-clock receipt
(ns since the epoch); publish_time = simulation time and sequence = step, both read from the
16-byte attachment (no payload is decoded or re-encoded). Chunks are zstd-compressed and the
file is flushed at least every `flush_every_s`, so a SIGKILL loses at most that much; a graceful
stop (SIGTERM/SIGINT) drains the queue and writes the summary, losing nothing it received.
Nothing is lost on the way either: the world publishes through cached zenoh-ext
AdvancedPublishers and this is an AdvancedSubscriber (history on start, recovery of gaps), and
`CatchUp` asks the caches again for whatever those two let through the cracks.
"""

from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import dataclass, field

from services import messages as msg
from services.transport import ZenohConfig, check_zenoh_config, open_session, stop_on_signals


@dataclass
class RecorderConfig:
    output: str = "run.mcap"
    key: str = "hnrn/**"
    world: str = "w0"
    """Comma-separated worlds; a token `hnrn/<world>/recorder/alive` for each (a world can wait for it)."""
    flush_every_s: float = 0.5
    """Half the 1 s budget: a SIGKILL then loses at most ~0.6 s (the loop wakes every 0.1 s)."""
    chunk_size: int = 512 * 1024
    history_s: float = 2.0
    """On start, fetch what the recorded streams' caches hold from this far back: a restarted
    recorder gets what was published while it started (and part of what its predecessor lost)."""
    queue_capacity: int = 1 << 16
    """Samples the receive FIFO holds while we write (a few seconds of a 32-robot run)."""
    catch_up_after_s: tuple[float, ...] = (1.5, 3.5)
    """Seconds after start at which the recorder asks every recorded stream's cache again for
    what was published since it started (see `CatchUp`)."""
    since_ns: int | None = None
    """A restarted recorder: fetch from the caches everything published since this wall time (ns
    since the epoch; its predecessor's death minus its last unflushed chunk), not only
    `history_s`. The recorded streams' caches hold 5 s (`RECORDED_CACHE_SAMPLES` at 10 Hz)."""
    zenoh: ZenohConfig = field(default_factory=ZenohConfig)


class McapSink:
    """Registers schemas and channels on first sight of a key; writes raw payloads."""

    def __init__(self, path: str, chunk_size: int):
        from mcap.writer import CompressionType, Writer

        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        self.file = open(path, "wb")
        self.writer = Writer(self.file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self.writer.start(profile="", library="hnrn-recorder")
        self.schemas: dict[str, int] = {}
        self.channels: dict[str, int] = {}
        self.messages = 0

    def channel(self, key: str, zenoh_encoding: str) -> int:
        cid = self.channels.get(key)
        if cid is not None:
            return cid
        mt = msg.message_type_for_key(key)
        if mt is None:
            # Outside the system (or garbage): stored as is, without a schema.
            cid = self.writer.register_channel(topic=key, message_encoding=zenoh_encoding or "unknown", schema_id=0)
        else:
            sid = self.schemas.get(mt.schema_name)
            if sid is None:
                sid = self.writer.register_schema(name=mt.schema_name, encoding="protobuf", data=mt.schema_data)
                self.schemas[mt.schema_name] = sid
            cid = self.writer.register_channel(topic=key, message_encoding="protobuf", schema_id=sid,
                                               metadata={"zenoh_encoding": zenoh_encoding})
        self.channels[key] = cid
        return cid

    def write(self, key: str, encoding: str, payload: bytes, attachment: bytes | None, log_ns: int) -> None:
        att = msg.decode_attachment(attachment)
        publish, sequence = (att[0], att[1]) if att is not None else (log_ns, 0)
        self.writer.add_message(self.channel(key, encoding), log_time=log_ns, data=payload,
                                publish_time=publish, sequence=sequence)
        self.messages += 1

    def flush(self) -> None:
        self.writer.flush()

    def close(self, metadata: dict | None = None) -> None:
        if metadata:
            self.writer.add_metadata("hnrn.recorder", {k: str(v) for k, v in metadata.items()})
        self.writer.finish()
        self.file.close()


KEEP_S = 8.0
"""How long a written sample's identity is remembered (a publisher's cache holds 5 s at 10 Hz):
a sample fetched again within this long is recognised and not written twice."""


class CatchUp:
    """Fetch again from the publishers' caches what zenoh-ext's AdvancedSubscriber did not hand us.

    Why: in the 10-minute soak, recorders restarted under load got nothing at all (neither
    history nor live samples) of some streams until ~0.4 s after their liveliness token, although
    the publishers' caches held those samples (84 lost on graceful paths). Which step lost them
    was not pinned down (history replies and DROP samples the router sheds towards a recorder
    swamped by that very history are candidates; zenoh-ext also delivers a stream from its first
    sample on, so what came before is not even a gap to it, and gaps it gives up on are only
    reported as missed). So: at `catch_up_after_s` after start, one query to every cache under our
    key for the samples published from 1 s before our start to the first catch-up (the later
    ones ask again: their replies may be dropped too), and after every miss zenoh-ext reports,
    a query to that one publisher's cache for its last 6 s; replies go through the same
    writer, which skips samples it already wrote (publisher timestamp + key: every recorded
    stream is timestamped, see `services.transport.zenoh_config`)."""

    def __init__(self, session, key: str, started_ns: int, after_s: tuple[float, ...], capacity: int,
                 lead_s: float = 1.0):
        import zenoh

        self.zenoh = zenoh
        self.lead_s = lead_s
        self.session = session
        self.key = key
        self.started_ns = started_ns
        self.t0 = time.monotonic()
        self.due = sorted(after_s)
        self.first_s = self.due[0] if self.due else 0.0
        self.capacity = capacity
        self.pending: list = []  # open queries' reply channels
        self.misses: list = []  # EntityGlobalIds zenoh-ext reported samples missed for
        self.last_query: dict[str, float] = {}  # source -> when we last asked it
        self.queries = 0

    def _ask(self, selector: str) -> None:
        z = self.zenoh
        self.pending.append(self.session.get(
            selector, z.handlers.FifoChannel(self.capacity), target=z.QueryTarget.ALL,
            consolidation=z.ConsolidationMode.NONE, accept_replies=z.ReplyKeyExpr.ANY, timeout=10.0))
        self.queries += 1

    def _window(self, until_s: float | None = None) -> str:
        """From `lead_s` before our start (1 s, or back to a predecessor's death) to `until_s`
        after it (None: now), as times relative to `now`: each publisher evaluates them on its clock."""
        age = (time.time_ns() - self.started_ns) / 1e9
        end = "" if until_s is None else f"now(-{max(0.0, age - until_s):.3f}s)"
        return f"_time=[now(-{age + self.lead_s:.3f}s)..{end}]"

    def on_miss(self, miss) -> None:  # zenoh-ext's callback: only note it (never block there)
        self.misses.append(miss.source)

    def poll(self) -> None:
        """Send the queries that are due (call from the writer's loop)."""
        now = time.monotonic()
        while self.due and now - self.t0 >= self.due[0]:
            self.due.pop(0)
            # the start-up turbulence only: every catch-up asks for the same first seconds (the
            # later ones again for what the first one's replies lost), not for all since
            self._ask(f"{self.key}/@adv/**?{self._window(self.first_s)}")
        while self.misses:
            src = self.misses.pop(0)
            name = f"{src.zid}/{src.eid}"
            if now - self.last_query.get(name, -1e9) < 0.5:
                continue  # asked this publisher a moment ago: those replies are on their way
            self.last_query[name] = now
            self._ask(f"{self.key}/@adv/pub/{src.zid}/{src.eid}/**?_time=[now(-{KEEP_S - 2.0:g}s)..]")

    def replies(self):
        """Samples that came back so far (finished queries are dropped)."""
        still = []
        for channel in self.pending:
            while True:
                try:
                    reply = channel.try_recv()
                except Exception:  # the query is over and its channel drained
                    reply = None
                    channel = None
                if reply is None:
                    break
                if reply.ok is not None:
                    yield reply.ok
            if channel is not None:
                still.append(channel)
        self.pending = still


class Written:
    """(key, publisher timestamp: time and session id) of every sample written in the last `KEEP_S` s."""

    def __init__(self):
        from collections import deque

        self.ids: set = set()
        self.order = deque()

    def add(self, ident) -> bool:
        """False when `ident` was written already."""
        if ident in self.ids:
            return False
        now = time.monotonic()
        self.ids.add(ident)
        self.order.append((now, ident))
        while self.order and now - self.order[0][0] > KEEP_S:
            self.ids.discard(self.order.popleft()[1])
        return True


def check_config(config: RecorderConfig) -> None:
    """Everything that can be wrong with a recorder's config, before any session is opened."""
    from hnrn_core.errors import UserError

    check_zenoh_config(config.zenoh)
    if not config.output:
        raise UserError("--output is empty: pass FILE.mcap")
    if os.path.isdir(config.output):
        raise UserError(f"--output {config.output} is a directory: pass FILE.mcap")
    for name in ("flush_every_s", "history_s"):
        if not getattr(config, name) > 0:
            raise UserError(f"--{name[:-2].replace('_', '-')} must be positive, got {getattr(config, name)}")
    if any(not t > 0 for t in config.catch_up_after_s):
        raise UserError(f"catch-up times must be positive, got {config.catch_up_after_s}")
    if config.chunk_size < 1024 or config.queue_capacity < 1:
        raise UserError("chunk_size must be >= 1024 bytes and queue_capacity >= 1")
    if not config.world or any(not w.strip() or any(c in w for c in "/*$?#") for w in config.world.split(",")):
        raise UserError(f"--world {config.world!r}: pass comma-separated world names (w0,w1)")


def main(config: RecorderConfig) -> int:
    import zenoh
    import zenoh.ext as zx

    check_config(config)

    stop = stop_on_signals()
    missed = [0]
    sink = McapSink(config.output, config.chunk_size)
    started = time.time_ns()
    # A restarted recorder's history reaches back to its predecessor's last flushed chunk.
    lead_s = max(1.0, (started - config.since_ns) / 1e9) if config.since_ns else 1.0
    history_s = max(config.history_s, lead_s + 0.5) if config.since_ns else config.history_s
    written = Written()
    counts = {"duplicates": 0, "caught_up": 0}
    catch_up = None
    try:
        with open_session(config.zenoh) as session:
            catch_up = CatchUp(session, config.key, started, config.catch_up_after_s, config.queue_capacity, lead_s)

            def on_miss(miss) -> None:  # samples zenoh-ext gave up on: ask their cache again
                missed[0] += int(miss.nb)
                catch_up.on_miss(miss)

            # A Rust-side FIFO: Zenoh's receive thread never waits for our GIL (a Python callback
            # must, and while it waits the router's queue towards us fills). History fetches what
            # the recorded streams' caches hold from before we started (what was published while
            # a restarted recorder came up); recovery fetches any sample a DROP stream lost on
            # its way (a gap in the sequence numbers, or one a heartbeat reveals); `CatchUp`
            # fetches what those two still missed.
            sub = zx.declare_advanced_subscriber(
                session, config.key, zenoh.handlers.FifoChannel(config.queue_capacity),
                # Not detect_late_publishers: measured with 96 cached streams, its per-publisher
                # queries lost a third of the history; the one query at start delivered all of it.
                # Publishers that appear later (a world starting after us, a restarted agent)
                # have published nothing we could have missed.
                history=zx.HistoryConfig(detect_late_publishers=False, max_age=history_s),
                recovery=zx.RecoveryConfig(periodic_queries=None, heartbeat=True))
            miss_listener = sub.sample_miss_listener(on_miss)
            tokens = [session.liveliness().declare_token(msg.alive_key(w.strip(), "recorder"))
                      for w in config.world.split(",")]
            last_flush = time.monotonic()

            def write(sample, caught: bool) -> None:
                key = str(sample.key_expr)
                ts = sample.timestamp
                if ts is not None and not written.add((key, ts.get_time_as_ntp64(), str(ts.get_id()))):
                    counts["duplicates"] += 1
                    return
                att = sample.attachment
                sink.write(key, str(sample.encoding), sample.payload.to_bytes(),
                           att.to_bytes() if att is not None else None, time.time_ns())
                if caught:
                    counts["caught_up"] += 1

            def drain() -> int:
                n = 0
                while (sample := sub.try_recv()) is not None:
                    write(sample, False)
                    n += 1
                catch_up.poll()
                for sample in catch_up.replies():
                    write(sample, True)
                    n += 1
                return n

            while not stop.is_set():
                if not drain():
                    stop.wait(0.005)
                if time.monotonic() - last_flush >= config.flush_every_s:
                    sink.flush()
                    last_flush = time.monotonic()
            for token in tokens:
                token.undeclare()
            drain()  # what was received before the stop is written too (the FIFO dies with `sub`)
            miss_listener.undeclare()
            sub.undeclare()
    finally:
        sink.close({"key": config.key, "started_ns": started, "stopped_ns": time.time_ns(),
                    "messages": sink.messages, "missed_reported": missed[0],
                    "caught_up": counts["caught_up"], "duplicates_skipped": counts["duplicates"],
                    "catch_up_queries": catch_up.queries if catch_up is not None else 0,
                    "config": json.dumps({"flush_every_s": config.flush_every_s, "history_s": history_s,
                                          "since_ns": config.since_ns,
                                          "catch_up_after_s": list(config.catch_up_after_s)})})
    print(f"recorder: {sink.messages} messages on {len(sink.channels)} channels -> {config.output}; "
          f"{counts['caught_up']} first written from its catch-up queries to the publishers' caches "
          f"({missed[0]} reported missed by zenoh-ext)", file=sys.stderr, flush=True)
    return 0
