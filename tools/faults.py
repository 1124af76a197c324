"""A system of real service processes to break on purpose (fault tests and `hnrn bench soak`).

`Cluster` starts a router and any services as `python -m services.main ROLE ...` children (fresh
interpreters, each in its own process group, each tagged in its environment so that nothing it
spawns can hide), kills them with any signal, restarts them with the same arguments, samples
their RSS, and closes everything in the launcher's order. `Observer` is a Zenoh client that
watches what a world says (events, per-robot state, commands, clock) so a test can assert on
behaviour: who was marked lost when, which robot moved after which step.
"""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from deploy.launch import rss_mb
from deploy.processes import signal_group, stop_process_group

REPO = Path(__file__).resolve().parent.parent


@dataclass
class Child:
    name: str
    role: str
    argv: list[str]
    proc: subprocess.Popen
    starts: int = 1


class Cluster:
    """Router + services on loopback; `close()` (or the context manager) leaves nothing behind."""

    def __init__(self, log_dir: Path, tag: str | None = None, env: dict | None = None, router_config: str | None = None):
        from services.transport import free_port

        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.tag = tag or f"hnrn-cluster-{os.getpid()}-{self.port}"
        self.env = dict(os.environ, PYTHONUNBUFFERED="1", HNRN_TEST_TAG=self.tag, **(env or {}))
        self.children: dict[str, Child] = {}
        self._logs: list = []
        self.router_config = router_config

    def __enter__(self) -> "Cluster":
        from services.transport import wait_for_port

        extra = ["--zenoh-config", self.router_config] if self.router_config else []
        self.start("router", "router", ["--listen", self.endpoint, *extra], connect=False)
        if not wait_for_port("127.0.0.1", self.port, 15.0):
            self.close()
            raise RuntimeError(f"router did not listen on {self.endpoint}: {self.log('router')}")
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _spawn(self, name: str, role: str, argv: list[str]) -> subprocess.Popen:
        log = open(self.log_dir / f"{name}.log", "ab")
        self._logs.append(log)
        return subprocess.Popen([sys.executable, "-m", "services.main", role, *argv], cwd=str(REPO), env=self.env,
                                stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)

    def start(self, name: str, role: str, argv: list[str], connect: bool = True) -> subprocess.Popen:
        full = [*argv, "--connect", self.endpoint] if connect else list(argv)
        old = self.children.get(name)
        proc = self._spawn(name, role, full)
        self.children[name] = Child(name, role, full, proc, (old.starts + 1) if old else 1)
        return proc

    def restart(self, name: str) -> subprocess.Popen:
        c = self.children[name]
        self.stop(name)
        c.proc = self._spawn(name, c.role, c.argv)
        c.starts += 1
        return c.proc

    def kill(self, name: str, sig: int = signal.SIGKILL) -> None:
        """Signal the child's whole process group (what a crash or `kill -9` of the service does)."""
        p = self.children[name].proc
        if p.poll() is None:
            signal_group(p, sig)
            if sig == signal.SIGKILL:
                p.wait()

    def stop(self, name: str, timeout_s: float = 10.0) -> int | None:
        return stop_process_group(self.children[name].proc, timeout_s)

    def alive(self, name: str) -> bool:
        return self.children[name].proc.poll() is None

    def wait(self, name: str, timeout_s: float) -> int:
        return self.children[name].proc.wait(timeout_s)

    def rss(self) -> dict[str, float]:
        out = {}
        for name, c in self.children.items():
            if c.proc.poll() is None:
                r = rss_mb(c.proc.pid)
                if r is not None:
                    out[name] = r
        return out

    def log(self, name: str, lines: int = 20) -> str:
        try:
            return "\n".join((self.log_dir / f"{name}.log").read_text(errors="replace").splitlines()[-lines:])
        except OSError:
            return ""

    def close(self) -> None:
        order = ("agent", "learner", "world", "recorder", "router")
        for role in order:
            for name, c in list(self.children.items()):
                if c.role == role:
                    self.stop(name, timeout_s=10.0 if role == "recorder" else 5.0)
        for c in self.children.values():
            if c.proc.poll() is None:
                c.proc.kill()
                c.proc.wait()
        for log in self._logs:
            log.close()
        self._logs.clear()


@dataclass
class Seen:
    """What the observer collected; lists are appended from the Zenoh thread via a queue."""

    events: list = field(default_factory=list)  # (wall_s, Event)
    states: dict = field(default_factory=dict)  # robot -> list of (wall_s, RobotState)
    cmds: dict = field(default_factory=dict)  # robot -> list of (wall_s, CmdVel)
    clock: list = field(default_factory=list)  # (wall_s, Clock)
    actors: list = field(default_factory=list)  # (wall_s, version)
    diagnostics: dict = field(default_factory=dict)  # robot -> list of (wall_s, Diagnostics)
    experience_msgs: int = 0


class Observer:
    """A Zenoh client decoding a world's traffic into `Seen` (callbacks only enqueue)."""

    def __init__(self, endpoint: str, world: str = "w0", cmds: bool = True, states: bool = True):
        from services import messages as msg
        from services.transport import ZenohConfig, open_session

        self.msg = msg
        self.world = world
        self.seen = Seen()
        self.lock = threading.Lock()
        self._q: queue.SimpleQueue = queue.SimpleQueue()
        self.session = open_session(ZenohConfig(mode="client", connect=[endpoint]))
        keys = [msg.world_key(world, "events"), msg.world_key(world, "clock"), msg.actor_key(world),
                f"hnrn/{world}/*/experience", f"hnrn/{world}/*/diagnostics"]
        if states:
            keys.append(f"hnrn/{world}/*/state")
        if cmds:
            keys.append(f"hnrn/{world}/*/cmd_vel")
        self.subs = [self.session.declare_subscriber(k, self._on) for k in keys]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._drain, daemon=True)
        self._thread.start()

    def _on(self, sample) -> None:
        self._q.put((time.monotonic(), str(sample.key_expr), sample.payload.to_bytes()))

    def _drain(self) -> None:
        msg = self.msg
        while not self._stop.is_set() or not self._q.empty():
            try:
                t, key, data = self._q.get(timeout=0.1)
            except queue.Empty:
                continue
            topic = key.rsplit("/", 1)[1]
            try:
                with self.lock:
                    if topic == "events":
                        self.seen.events.append((t, msg.decode_event(data, key)))
                    elif topic == "clock":
                        self.seen.clock.append((t, msg.decode_clock(data, key)))
                    elif topic == "state":
                        s = msg.decode_state(data, key)
                        self.seen.states.setdefault(s.robot, []).append((t, s))
                    elif topic == "cmd_vel":
                        c = msg.decode_cmd_vel(data, key)
                        self.seen.cmds.setdefault(c.robot, []).append((t, c))
                    elif topic == "actor":
                        self.seen.actors.append((t, msg.decode_actor(data, key).version))
                    elif topic == "diagnostics":
                        d = msg.decode_diagnostics(data, key)
                        self.seen.diagnostics.setdefault(d.robot, []).append((t, d))
                    elif topic == "experience":
                        self.seen.experience_msgs += 1
            except msg.DecodeError:
                continue

    def live_tokens(self, key: str = "hnrn/**") -> set[str]:
        """Liveliness tokens present now (a liveliness query through the router)."""
        return {str(r.ok.key_expr) for r in self.session.liveliness().get(key, timeout=2.0) if r.ok is not None}

    def events(self, kind: str | None = None) -> list:
        with self.lock:
            return [(t, e) for t, e in self.seen.events if kind is None or e.kind == kind]

    def wait_for(self, predicate, timeout_s: float, what: str) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self.lock:
                if predicate(self.seen):
                    return
            time.sleep(0.02)
        raise TimeoutError(f"gave up after {timeout_s:g} s waiting for {what}")

    def close(self) -> None:
        for s in self.subs:
            s.undeclare()
        self.session.close()
        self._stop.set()
        self._thread.join(5.0)

    def __enter__(self) -> "Observer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
