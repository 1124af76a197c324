"""The Foxglove bridge: every `hnrn/**` message, as it is on the wire, served live to Foxglove.

`hnrn launch --foxglove` runs it; open Foxglove, connect to ws://127.0.0.1:8765 (only loopback
by default) and load deploy/foxglove/hnrn-layout.json. Channels are the Zenoh keys with the same
protobuf schemas the recorder writes to MCAP (Foxglove draws LaserScan, PoseInFrame and
SceneUpdate natively), so a live run and its recording look the same. Needs `foxglove-sdk`.
"""

from __future__ import annotations

import queue
import sys
from dataclasses import dataclass, field

from hnrn_core.errors import UserError
from services import messages as msg
from services.transport import ZenohConfig, inbox_queue, open_session, stop_on_signals


@dataclass
class FoxgloveConfig:
    host: str = "127.0.0.1"
    port: int = 8765
    key: str = "hnrn/**"
    zenoh: ZenohConfig = field(default_factory=ZenohConfig)


def main(config: FoxgloveConfig) -> int:
    try:
        import foxglove
    except ImportError:
        raise UserError("--foxglove needs foxglove-sdk: pip install foxglove-sdk") from None
    stop = stop_on_signals()
    inbox: queue.Queue = inbox_queue()
    channels: dict[str, object] = {}
    served = skipped = failed = 0
    server = foxglove.start_server(name="hnrn", host=config.host, port=config.port)
    print(f"foxglove: serving ws://{config.host}:{config.port}", file=sys.stderr, flush=True)
    try:
        with open_session(config.zenoh) as session:
            sub = session.declare_subscriber(config.key, lambda s: inbox.put((str(s.key_expr), s.payload.to_bytes(),
                                                                              s.attachment.to_bytes() if s.attachment is not None else None)))
            while not stop.is_set():
                try:
                    key, data, att = inbox.get(timeout=0.2)
                except queue.Empty:
                    continue
                try:
                    ch = channels.get(key)
                    if ch is None:
                        mt = msg.message_type_for_key(key)
                        if mt is None:
                            skipped += 1
                            continue  # not ours: nothing Foxglove could decode
                        schema = foxglove.Schema(name=mt.schema_name, encoding="protobuf", data=mt.schema_data)
                        ch = channels[key] = foxglove.Channel(key, schema=schema, message_encoding="protobuf")
                    a = msg.decode_attachment(att)
                    ch.log(data, log_time=a[0] if a else None)
                    served += 1
                except Exception as exc:  # one message Foxglove refuses must not end the live view
                    failed += 1
                    if failed == 1:
                        print(f"foxglove: could not serve a message on {key}: {exc} (counted, not served)",
                              file=sys.stderr, flush=True)
            sub.undeclare()
    finally:
        server.stop()
    print(f"foxglove: {served} messages served, {skipped} not ours skipped, {failed} refused", file=sys.stderr, flush=True)
    return 0
