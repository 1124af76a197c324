"""The recorder service: every message on `hnrn/**` into one MCAP file, as it came off the wire.

Channel topic = the Zenoh key; schema = the key's message type (`messages.message_type_for_key`,
protobuf FileDescriptorSet, Foxglove well-known where one fits); log_time = wall-clock receipt
(ns since the epoch); publish_time = simulation time and sequence = step, both read from the
16-byte attachment (no payload is decoded or re-encoded). Chunks are zstd-compressed and the
file is flushed at least every `flush_every_s`, so a SIGKILL loses at most that much; a graceful
stop (SIGTERM/SIGINT) drains the queue and writes the summary, losing nothing it received.
Nothing is lost on the way either: the world publishes through cached zenoh-ext
AdvancedPublishers and this is an AdvancedSubscriber (history on start, recovery of gaps).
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

    def on_miss(miss) -> None:  # samples the publisher's cache no longer had: lost for good
        missed[0] += int(miss.nb)

    sink = McapSink(config.output, config.chunk_size)
    started = time.time_ns()
    try:
        with open_session(config.zenoh) as session:
            # A Rust-side FIFO: Zenoh's receive thread never waits for our GIL (a Python callback
            # must, and while it waits the router's queue towards us fills). History fetches what
            # the recorded streams' caches hold from before we started (what was published while
            # a restarted recorder came up); recovery fetches any sample a DROP stream lost on
            # its way (a gap in the sequence numbers, or one a heartbeat reveals).
            sub = zx.declare_advanced_subscriber(
                session, config.key, zenoh.handlers.FifoChannel(config.queue_capacity),
                # Not detect_late_publishers: measured with 96 cached streams, its per-publisher
                # queries lost a third of the history; the one query at start delivered all of it.
                # Publishers that appear later (a world starting after us, a restarted agent)
                # have published nothing we could have missed.
                history=zx.HistoryConfig(detect_late_publishers=False, max_age=config.history_s),
                recovery=zx.RecoveryConfig(periodic_queries=None, heartbeat=True))
            miss_listener = sub.sample_miss_listener(on_miss)
            tokens = [session.liveliness().declare_token(msg.alive_key(w.strip(), "recorder"))
                      for w in config.world.split(",")]
            last_flush = time.monotonic()

            def drain() -> int:
                n = 0
                while (sample := sub.try_recv()) is not None:
                    att = sample.attachment
                    sink.write(str(sample.key_expr), str(sample.encoding), sample.payload.to_bytes(),
                               att.to_bytes() if att is not None else None, time.time_ns())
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
                    "messages": sink.messages, "unrecovered_misses": missed[0],
                    "config": json.dumps({"flush_every_s": config.flush_every_s, "history_s": config.history_s})})
    print(f"recorder: {sink.messages} messages on {len(sink.channels)} channels -> {config.output}"
          f"{f'; {missed[0]} samples missed and not recoverable' if missed[0] else ''}",
          file=sys.stderr, flush=True)
    return 0
