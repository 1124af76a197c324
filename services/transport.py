"""Zenoh sessions and process lifetimes, shared by every service.

Topology (checked on zenoh 1.10): peers with gossip scouting off do not route for each other,
so one process that every other process connects to must be a router: locally `hnrn serve
router` listens on tcp/127.0.0.1:<free port> and world, agents, learner and recorder connect to
it as clients (the same shape as a multi-host deployment, where the router runs on one host).
Multicast and gossip scouting are always off: nothing is discovered, everything is configured.

Lifetimes: a session with callback subscribers must be closed before the interpreter exits or
the process hangs (ZENOH-NOTES), so every service runs inside `with open_session(...)` and turns
SIGTERM/SIGINT into a `stop` event; children of the launcher also ask the kernel to send them
SIGTERM when the launcher dies (prctl PR_SET_PDEATHSIG), so no process outlives a run.
"""

from __future__ import annotations

import ctypes
import json
import os
import queue
import signal
import socket
import threading
import time
from dataclasses import dataclass, field

from hnrn_core.errors import UserError

DEFAULT_PORT = 7447
LOWLATENCY_STATE_LIMIT = 48_000
"""Bytes: the largest state payload the router passes on (a 360-beam state is ~3 KB; this holds
~5 900 beams). Below the low-latency batch of 49152 bytes, with room for Zenoh's headers."""
TX_QUEUE_BATCHES = 16
"""Zenoh tx queue length (64 KB batches) of the data priority, see `zenoh_config`; 16 is zenoh's
maximum (a larger value passes config validation but panics the transport: RBLEN)."""


@dataclass
class ZenohConfig:
    """How a process joins the Zenoh network (layered: file, then these fields)."""

    mode: str = "client"
    """client (every service), router (`hnrn serve router`) or peer."""
    connect: list[str] = field(default_factory=lambda: [f"tcp/127.0.0.1:{DEFAULT_PORT}"])
    """Endpoints to connect to (the router)."""
    listen: list[str] = field(default_factory=list)
    """Endpoints to listen on (the router)."""
    config_file: str | None = None
    """A Zenoh json5 config used as the base (multi-host deployments, access control)."""
    shared_memory: bool = False
    """Zenoh's implicit shared memory for messages > 3 KB. Off: with it, every process maps the
    16 MB pools of the processes it hears from (an agent receiving actor weights and sending
    experience grew from 52 to 118 MB RSS, all /dev/shm/*.zenoh), and a SIGKILLed process
    leaves its pool file behind; our messages are small enough for TCP."""
    connect_timeout_s: float = 10.0
    """Give up (with a clear error) when the router cannot be reached at start."""
    lowlatency: bool = False
    """Ask for Zenoh's low-latency transport: a message is written to the socket by the thread
    that puts it, not handed to a tx thread (an agent's step: ~50 us less of Zenoh's thread CPU,
    a cold thread wake-up less). A link is low-latency only where both ends ask (the router
    offers it); it carries no QoS priorities (so QoS is off in this session) and no message over
    its batch (49152 bytes, no fragmentation): an agent's actor weights (~100 KB) and experience
    go over a second, ordinary session (`services/agent.py`)."""


def zenoh_config(cfg: ZenohConfig):
    """A `zenoh.Config`: the file if any, then mode, endpoints and scouting off."""
    import zenoh

    if cfg.config_file:
        if not os.path.exists(cfg.config_file):
            raise UserError(f"zenoh config {cfg.config_file} not found: pass an existing json5 file")
        conf = zenoh.Config.from_file(cfg.config_file)
    else:
        conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(cfg.mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    conf.insert_json5("transport/shared_memory/enabled", "true" if cfg.shared_memory else "false")
    # Every sample carries its publisher's timestamp: a recorder's history query asks for the last
    # few seconds (`_time=[now(-Ns)..]`), which only timestamped cache entries can answer (without
    # them a cache returns all it holds: 20 MB at once from a 32-robot world).
    conf.insert_json5("timestamping/enabled", "true")
    if not cfg.config_file:
        # Realtime sensor streams are DROP: with zenoh's default 2-batch queue, a recorder that a
        # loaded host schedules late loses scans and states (seen at load 13 on 2 cores); 16
        # batches (allocated lazily) absorb that without delaying anyone.
        conf.insert_json5("transport/link/tx/queue/size/data", str(TX_QUEUE_BATCHES))
    if cfg.lowlatency:
        conf.insert_json5("transport/unicast/lowlatency", "true")
        conf.insert_json5("transport/unicast/qos/enabled", "false")  # zenoh: lowlatency requires it
        if cfg.mode == "router":
            # A low-latency link cannot fragment: one message over its batch (49152 bytes here)
            # and the receiving end closes the link ("Batch len is invalid"), losing what comes
            # until the client reconnects (the live fuzz test's 8 MB state did that to an agent).
            # So the router drops states that big before they reach an agent's link.
            conf.insert_json5("low_pass_filter", json.dumps([{
                "id": "low-latency-agents", "flows": ["egress"], "messages": ["put"],
                "key_exprs": ["hnrn/*/*/state"], "size_limit": LOWLATENCY_STATE_LIMIT}]))
    if cfg.connect and cfg.mode != "router":
        conf.insert_json5("connect/endpoints", json.dumps(list(cfg.connect)))
        conf.insert_json5("connect/timeout_ms", json.dumps(int(cfg.connect_timeout_s * 1000)))
        conf.insert_json5("connect/exit_on_failure", "true")
    elif cfg.connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(cfg.connect)))
    if cfg.listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(cfg.listen)))
    return conf


ENDPOINT_PROTOCOLS = ("tcp", "tls", "udp", "quic", "ws", "unixsock-stream", "unixpipe", "vsock", "serial")


def check_zenoh_config(cfg: ZenohConfig) -> None:
    """The Zenoh settings, checked before any session is opened (a bad endpoint would otherwise
    only show after the connect timeout): mode, config file, `proto/host:port` endpoints."""
    if cfg.mode not in ("client", "peer", "router"):
        raise UserError(f"zenoh mode {cfg.mode!r}: use client, peer or router")
    if cfg.config_file and not os.path.isfile(cfg.config_file):
        raise UserError(f"zenoh config {cfg.config_file} not found: pass an existing json5 file")
    for what, endpoints in (("--connect", cfg.connect), ("--listen", cfg.listen)):
        for ep in endpoints:
            proto, sep, rest = str(ep).partition("/")
            address = rest.split("#", 1)[0]
            if not sep or proto not in ENDPOINT_PROTOCOLS or not address:
                raise UserError(f"{what} {ep!r} is not a zenoh endpoint: use e.g. tcp/127.0.0.1:7447")
            if proto in ("tcp", "tls", "udp", "quic", "ws"):
                host, colon, port = address.rpartition(":")
                if not colon or not host or not port.isdigit() or not 0 < int(port) < 65536:
                    raise UserError(f"{what} {ep!r} needs host:port with a port in 1-65535: e.g. {proto}/127.0.0.1:7447")
    if cfg.connect_timeout_s <= 0:
        raise UserError(f"zenoh connect timeout must be positive, got {cfg.connect_timeout_s}")


AGENT_RUNTIME = "(rx: (worker_threads: 1))"
"""The Zenoh (tokio) runtime of an agent process: one rx worker instead of zenoh's two. An agent
has one link (to the router) and one message per step; a second worker only wakes up to look for
work to steal, a cold thread wake-up per message on a host where 32 agents share 2 cores.
Set through ZENOH_RUNTIME before the first session opens (a ZENOH_RUNTIME already set wins)."""


def use_agent_runtime() -> None:
    os.environ.setdefault("ZENOH_RUNTIME", AGENT_RUNTIME)


def open_session(cfg: ZenohConfig):
    """Open a session or raise UserError naming the endpoint (port in use, router down)."""
    import zenoh

    try:
        return zenoh.open(zenoh_config(cfg))
    except zenoh.ZError as exc:
        where = ", ".join(cfg.listen or cfg.connect)
        raise UserError(f"cannot open a zenoh {cfg.mode} session on {where}: {exc} "
                        f"(is the port free / the router running?)") from None


RECORDED_CACHE_SAMPLES = 50
"""Samples a recorded stream's publisher keeps per key (5 s at 10 Hz): what a recorder that missed
them (dropped under load, or started/restarted late) can still fetch."""
HEARTBEAT_S = 0.5
"""A recorded stream announces its last sequence number this often (only when it changed), so a
subscriber also notices a lost LAST sample of a stream and asks for it."""
AGENT_HEARTBEAT_S = 2.0
"""The same for an agent's streams (cmd_vel, diagnostics). Why longer: each heartbeat is a timer
wake-up plus a message, cold, in each of 32 agents on 2 cores; at 0.5 s they were ~5 % of an
agent's CPU (in-run A/B, 16 realtime agents: 1234 -> 1170 us per step with 5 s). A command stream
runs at 10 Hz while an episode runs, so a sample lost in its middle shows at the next one's
sequence number anyway; the heartbeat only matters for the last one, now noticed within 2 s."""


def declare_recorded_publisher(session, key: str, encoding, congestion_control, express: bool = False,
                               cache_samples: int = RECORDED_CACHE_SAMPLES, heartbeat_s: float = HEARTBEAT_S):
    """A publisher for a stream the recorder must not lose: a zenoh-ext AdvancedPublisher with a
    cache of the last `cache_samples` samples, sequence numbers + heartbeat (sample-miss
    detection) and a liveliness token (publisher detection). Plain subscribers (the agents) get
    its samples as from any publisher; the recorder's AdvancedSubscriber uses the extras to fetch
    what it missed from the cache, from the publisher's own process (Rust side, no GIL).
    Its key expressions live under `<key>/@adv/**` (see `deploy/security/acl.py`)."""
    import zenoh
    import zenoh.ext as zx

    # Replies keep zenoh's default QoS (measured: making them BLOCK at a low priority delivered
    # less of a late recorder's history, not more).
    return zx.declare_advanced_publisher(
        session, key, encoding=encoding, congestion_control=congestion_control, express=express,
        cache=zx.CacheConfig(max_samples=cache_samples),
        sample_miss_detection=zx.MissDetectionConfig(heartbeat=None, sporadic_heartbeat=heartbeat_s),
        publisher_detection=True)


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def wait_for_port(host: str, port: int, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            with socket.create_connection((host, port), timeout=0.2):
                return True
        except OSError:
            time.sleep(0.02)
    return False


def inbox_queue() -> queue.Queue:
    """The queue a service's Zenoh callbacks fill and its main thread drains with a timeout.

    Not queue.SimpleQueue: CPython 3.11's C SimpleQueue.get(timeout=...) recomputes the wait
    after a signal interrupts it and, when the signal's handler ran past the deadline, waits with
    the negative remainder, which means forever. A service SIGTERMed while idle then hung in its
    inbox, no message ever coming to wake it (gdb showed `hnrn serve foxglove` in
    PyThread_acquire_lock_timed with -71 us). queue.Queue waits on a threading lock, whose
    timed acquire stops at the deadline however often it is interrupted."""
    return queue.Queue()


def stop_on_signals(also: threading.Event | None = None) -> threading.Event:
    """An event set by SIGTERM/SIGINT (main thread only); services poll it between steps. `also`
    is set with it (an agent's main thread sleeps on one event for both a stop and a rejection)."""
    stop = threading.Event()

    def set_both():
        stop.set()
        if also is not None:
            also.set()

    def handler(signum, frame):
        # Not stop.set() here: Python runs this handler in the main thread between two bytecodes,
        # possibly while that thread is inside stop.wait() holding the event's own lock, and
        # set() would then wait for that lock forever (an agent orphaned by a SIGKILLed launcher
        # hung exactly so: gdb showed the handler's set() blocked inside the main thread's wait).
        threading.Thread(target=set_both, name="stop-signal", daemon=True).start()

    for sig in (signal.SIGTERM, signal.SIGINT):
        try:
            signal.signal(sig, handler)
        except ValueError:  # not the main thread (tests running main() in a thread)
            pass
    return stop


PR_SET_PDEATHSIG = 1
PARENT_WATCH_S = 2.0
"""How often a launcher's child checks that its parent is still the launcher (a backstop for
the parent-death signal)."""


def die_with_parent(parent_pid: int | None = None) -> None:
    """Ask Linux to SIGTERM this process when its parent dies; exit now if it already did.
    With `parent_pid`, a daemon thread also checks every PARENT_WATCH_S that the parent is still
    that process and, once it is not (re-parented: the parent died), sends this process the same
    SIGTERM. Why both: an agent of a SIGKILLed launcher was seen running on, re-parented to init,
    with no SIGTERM received; the check costs one wake-up per 2 s against 10 steps a second."""
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    except OSError:
        return
    if parent_pid is None:
        return
    if os.getppid() != parent_pid:
        os._exit(0)
    threading.Thread(target=_watch_parent, args=(parent_pid,), name="parent-watch", daemon=True).start()


def _watch_parent(parent_pid: int, period_s: float = PARENT_WATCH_S) -> None:
    while os.getppid() == parent_pid:
        time.sleep(period_s)
    os.kill(os.getpid(), signal.SIGTERM)


def apply_launcher_environment() -> None:
    """Children of `hnrn launch` get HNRN_PARENT_PID: tie their life to the launcher's."""
    parent = os.environ.get("HNRN_PARENT_PID")
    if parent and parent.isdigit():
        die_with_parent(int(parent))


def now_ns() -> int:
    return time.time_ns()
