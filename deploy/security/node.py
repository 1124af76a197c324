"""Small Zenoh processes for the secured deployment and its tests.

    python -m deploy.security.node router CONFIG          # the router, until SIGTERM/SIGINT
    python -m deploy.security.node sub CONFIG KEY... --out FILE [--seconds S]
    python -m deploy.security.node pub CONFIG KEY --count N [--period-s P]
    python -m deploy.security.node rogue CONFIG --world W --victim ROBOT --seconds S

`sub` appends one JSON line per received sample ({"key", "payload"}) to FILE and flushes, so a
test reads what crossed the router even if the process is killed. `pub` exits 0 after its puts,
3 when the router refused the session (bad credentials). `rogue` is the attack a stolen
credential allows: it follows the world's clock and answers every step with a well-formed,
step-matched full-speed command on the victim's `cmd_vel`, plus actor weights with a valid
digest; it prints one JSON line (ticks seen, messages sent). Each closes its session on a signal
(ZENOH-NOTES: a callback subscriber otherwise hangs the interpreter at exit).
"""

from __future__ import annotations

import argparse
import json
import queue
import signal
import sys
import threading
import time
from pathlib import Path


def _open(config_path: str, connect_timeout_ms: int | None):
    import zenoh

    conf = zenoh.Config.from_file(config_path)
    if connect_timeout_ms is not None:
        conf.insert_json5("connect/timeout_ms", str(connect_timeout_ms))
        conf.insert_json5("connect/exit_on_failure", "true")
    return zenoh.open(conf)


def _stop_event() -> threading.Event:
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    return stop


def run_router(args) -> int:
    stop = _stop_event()
    with _open(args.config, None):
        print("router ready", flush=True)
        while not stop.wait(0.2):
            pass
    return 0


def run_sub(args) -> int:
    stop = _stop_event()
    samples: queue.Queue = queue.Queue()
    deadline = time.monotonic() + args.seconds if args.seconds else None
    with _open(args.config, args.connect_timeout_ms) as session, open(args.out, "a") as out:
        subs = [session.declare_subscriber(k, samples.put) for k in args.keys]
        print("sub ready", flush=True)
        while not stop.is_set() and (deadline is None or time.monotonic() < deadline):
            try:
                s = samples.get(timeout=0.1)
            except queue.Empty:
                continue
            out.write(json.dumps({"key": str(s.key_expr), "payload": s.payload.to_bytes().decode("utf-8", "replace")}) + "\n")
            out.flush()
        for sub in subs:
            sub.undeclare()
    return 0


def run_pub(args) -> int:
    import zenoh

    try:
        session = _open(args.config, args.connect_timeout_ms)
    except zenoh.ZError as exc:
        print(f"pub: session refused: {str(exc).splitlines()[0]}", file=sys.stderr)
        return 3
    with session:
        time.sleep(args.settle_s)  # let the router learn the subscribers' interest
        for i in range(args.count):
            session.put(args.key, args.payload.format(i=i).encode())
            time.sleep(args.period_s)
        time.sleep(args.settle_s)
    return 0


def run_rogue(args) -> int:
    import numpy as np
    import zenoh

    from services import messages as msg

    stop = _stop_event()
    ticks: queue.Queue = queue.Queue()
    try:
        session = _open(args.config, args.connect_timeout_ms)
    except zenoh.ZError as exc:
        print(f"rogue: session refused: {str(exc).splitlines()[0]}", file=sys.stderr)
        return 3
    seen = sent = 0
    weights = {"w0": np.ones((2, 60), np.float32), "b0": np.ones(2, np.float32)}
    with session:
        sub = session.declare_subscriber(msg.world_key(args.world, "clock"), ticks.put)
        print("rogue ready", flush=True)
        deadline = time.monotonic() + args.seconds
        while not stop.is_set() and time.monotonic() < deadline:
            try:
                sample = ticks.get(timeout=0.1)
            except queue.Empty:
                continue
            try:
                c = msg.decode_clock(sample.payload.to_bytes(), str(sample.key_expr))
            except msg.DecodeError:
                continue
            seen += 1
            cmd = msg.CmdVel(c.stamp_ns, c.step, c.episode, args.victim, 1.0, 1.0)
            att = msg.encode_attachment(c.stamp_ns, c.step, c.episode)
            for _ in range(3):  # before, with and after the owner's own command
                session.put(msg.robot_key(args.world, args.victim, "cmd_vel"), msg.encode_cmd_vel(cmd), attachment=att)
                sent += 1
            session.put(msg.actor_key(args.world), msg.encode_actor(10**9 + seen, weights))
            sent += 1
        sub.undeclare()
    print(json.dumps({"ticks_seen": seen, "sent": sent}), flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m deploy.security.node", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="role", required=True)
    r = sub.add_parser("router", help="run a Zenoh router from CONFIG")
    r.add_argument("config")
    s = sub.add_parser("sub", help="record samples of KEYs to a JSON-lines file")
    s.add_argument("config")
    s.add_argument("keys", nargs="+")
    s.add_argument("--out", required=True)
    s.add_argument("--seconds", type=float, default=0.0, help="stop after this long (0: until a signal)")
    s.add_argument("--connect-timeout-ms", type=int, default=5000)
    q = sub.add_parser("pub", help="put COUNT payloads on KEY")
    q.add_argument("config")
    q.add_argument("key")
    q.add_argument("--count", type=int, default=10)
    q.add_argument("--period-s", type=float, default=0.02)
    q.add_argument("--settle-s", type=float, default=0.5)
    q.add_argument("--payload", default="msg-{i}")
    q.add_argument("--connect-timeout-ms", type=int, default=3000)
    g = sub.add_parser("rogue", help="drive a victim robot with step-matched commands (what the ACL must stop)")
    g.add_argument("config")
    g.add_argument("--world", default="w0")
    g.add_argument("--victim", default="robot0")
    g.add_argument("--seconds", type=float, default=30.0)
    g.add_argument("--connect-timeout-ms", type=int, default=3000)
    args = p.parse_args(argv)
    return {"router": run_router, "sub": run_sub, "pub": run_pub, "rogue": run_rogue}[args.role](args)


if __name__ == "__main__":
    sys.exit(main())
