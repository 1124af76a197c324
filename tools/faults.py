"""A system of real service processes to break on purpose (fault tests).

`Cluster` is the launcher's supervisor (`deploy.supervisor.Supervisor`) with a router of its own
on a free loopback port, driven by hand: start any service by name, kill it with any signal,
restart it with the same arguments, read its RSS, and close everything in the launcher's order
(SIGTERM, SIGUSR1 for a stack dump, SIGKILL). Every child carries `HNRN_TEST_TAG` in its
environment, so nothing it spawns can hide. `Observer` is the launcher's Zenoh observer
(`deploy.observer.FleetObserver`) of one world's traffic: events, clock, actor weights,
experience, diagnostics, and per-robot states and commands unless told otherwise.
"""

from __future__ import annotations

import os
import signal
import subprocess
from pathlib import Path

from deploy.observer import FleetObserver, Seen  # noqa: F401  (Seen: what tests' predicates read)
from deploy.supervisor import REPO, Supervisor  # noqa: F401  (REPO: tests start helpers from it)


class Cluster:
    """Router + services on loopback; `close()` (or the context manager) leaves nothing behind."""

    def __init__(self, log_dir: Path, tag: str | None = None, env: dict | None = None, router_config: str | None = None):
        from services.transport import free_port

        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.tag = tag or f"hnrn-cluster-{os.getpid()}-{self.port}"
        extra = {"HNRN_TEST_TAG": self.tag, **(env or {})}
        self.sup = Supervisor(Path(log_dir), env=extra, prog="cluster")
        self.env = dict(os.environ, PYTHONUNBUFFERED="1", **extra)
        """The children's environment (for helpers a test starts itself)."""
        self.router_config = router_config

    @property
    def children(self):
        return self.sup.children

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

    def start(self, name: str, role: str, argv: list[str], connect: bool = True) -> subprocess.Popen:
        full = [role, *argv, "--connect", self.endpoint] if connect else [role, *argv]
        return self.sup.spawn(role, name, full).proc

    def restart(self, name: str) -> subprocess.Popen:
        c = self.children[name]
        self.stop(name)
        return self.sup.spawn(c.role, name, c.argv, cpu=c.cpu).proc

    def kill(self, name: str, sig: int = signal.SIGKILL) -> None:
        """Signal the child's whole process group (what a crash or `kill -9` of the service does)."""
        self.sup.kill(name, sig)

    def stop(self, name: str, timeout_s: float = 10.0) -> int | None:
        return self.sup.stop_one(name, timeout_s)

    def alive(self, name: str) -> bool:
        return self.sup.alive(name)

    def wait(self, name: str, timeout_s: float) -> int:
        return self.sup.wait(name, timeout_s)

    def rss(self) -> dict[str, float]:
        out = {}
        for name in self.children:
            r = self.sup.rss_mb(name)
            if r is not None:
                out[name] = r
        return out

    def log(self, name: str, lines: int = 20) -> str:
        return self.sup.log_tail(name, lines)

    def close(self) -> None:
        self.sup.shutdown()


def Observer(endpoint: str, world: str = "w0", cmds: bool = True, states: bool = True) -> FleetObserver:
    """The fleet observer of one world, as the fault tests use it."""
    return FleetObserver(endpoint, [world], clock=True, events=True, states=states, cmds=cmds, actors=True,
                         experience=True, diagnostics=True)
