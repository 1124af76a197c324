"""The router: the one process every other one connects to (peers with gossip off do not route).

Locally the launcher runs it on tcp/127.0.0.1:<free port>; across hosts it runs on one host
with a reachable endpoint (`deploy/zenoh/router.json5`). It holds no state: restarting it lets
clients reconnect.
"""

from __future__ import annotations

import dataclasses
import sys
from dataclasses import dataclass, field

from services.transport import ZenohConfig, check_zenoh_config, open_session, stop_on_signals


@dataclass
class RouterConfig:
    zenoh: ZenohConfig = field(default_factory=lambda: ZenohConfig(mode="router", connect=[], listen=["tcp/127.0.0.1:7447"]))


def main(config: RouterConfig) -> int:
    check_zenoh_config(config.zenoh)
    stop = stop_on_signals()
    # Offer the low-latency transport: the agents' hot links take it, every other client
    # (world, recorder, learner, the agents' bulk sessions) keeps the ordinary one.
    with open_session(dataclasses.replace(config.zenoh, lowlatency=True)):
        print(f"router: listening on {', '.join(config.zenoh.listen)}", file=sys.stderr, flush=True)
        while not stop.wait(0.5):
            pass
    return 0
