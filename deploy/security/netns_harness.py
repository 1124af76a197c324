"""Linux network namespaces joined by veth links: separate "hosts" on one machine.

    with NetnsLab(["router", "world", "agents", "rogue"]) as lab:
        lab.popen("router", [sys.executable, "-m", "deploy.security.node", "router", cfg])
        lab.addr("router")   # -> "10.77.0.2", reachable from every other host of the lab

Topology: a hidden hub namespace holds a bridge; each named host is a namespace with one veth
(`eth0`, 10.77.0.k/24) plugged into the bridge, and its own loopback. A process in one host
reaches another only over its veth, i.e. over the network, as on separate machines. Veths are
created directly inside the namespaces, so nothing is added to the root namespace, and two labs
(different `tag`) never share a name. Needs root (CAP_SYS_ADMIN); `netns_unavailable()` says why
not, so tests can skip with a clear message. Exit kills every process started through the lab
(its whole process group) and deletes the namespaces.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import time

from deploy.supervisor import stop_process_group

SUBNET = "10.77.0"


def _ip(*argv: str, check: bool = True) -> subprocess.CompletedProcess:
    proc = subprocess.run(["ip", *argv], capture_output=True, text=True)
    if check and proc.returncode != 0:
        raise RuntimeError(f"ip {' '.join(argv)}: {proc.stderr.strip()}")
    return proc


def netns_unavailable() -> str | None:
    """None when namespaces can be created here, else the reason (for pytest.skip)."""
    if shutil.which("ip") is None:
        return "the `ip` command (iproute2) is not installed"
    name = f"hnrn-probe-{os.getpid()}"
    proc = _ip("netns", "add", name, check=False)
    if proc.returncode != 0:
        return f"`ip netns add` is not permitted here ({proc.stderr.strip() or 'no reason given'}); run as root"
    _ip("netns", "del", name, check=False)
    return None


def wait_for_log_text(path, proc: subprocess.Popen, text: str, timeout_s: float) -> None:
    """Block until `text` appears in the log file `path` of `proc` (a service started in a
    namespace says "ready" there); AssertionError with the log's tail if `proc` exits first or
    `timeout_s` passes."""
    from pathlib import Path

    path = Path(path)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if path.exists() and text in path.read_text(errors="replace"):
            return
        if proc.poll() is not None:
            tail = path.read_text(errors="replace")[-2000:] if path.exists() else ""
            raise AssertionError(f"{path.name}: {proc.args} exited {proc.returncode}: {tail}")
        time.sleep(0.05)
    raise AssertionError(f"{text!r} never appeared in {path}")


class NetnsLab:
    """Hosts as namespaces on one bridge; a context manager that cleans up after itself."""

    def __init__(self, hosts: list[str], tag: str | None = None, subnet: str = SUBNET):
        if len(set(hosts)) != len(hosts) or not hosts:
            raise ValueError("hosts must be distinct names")
        if len(hosts) > 250:
            raise ValueError("at most 250 hosts per lab")
        self.hosts = list(hosts)
        self.tag = tag or f"{os.getpid()}"
        self.subnet = subnet
        self._procs: list[subprocess.Popen] = []
        self._created: list[str] = []

    def ns(self, host: str) -> str:
        return f"hnrn-{self.tag}-{host}"

    def addr(self, host: str) -> str:
        return f"{self.subnet}.{self.hosts.index(host) + 2}"

    def __enter__(self) -> "NetnsLab":
        try:
            hub = self.ns("hub")
            self._add(hub)
            _ip("-n", hub, "link", "add", "br0", "type", "bridge")
            _ip("-n", hub, "link", "set", "br0", "up")
            for k, host in enumerate(self.hosts):
                ns = self.ns(host)
                self._add(ns)
                _ip("link", "add", "eth0", "netns", ns, "type", "veth", "peer", "name", f"v{k}", "netns", hub)
                _ip("-n", hub, "link", "set", f"v{k}", "master", "br0")
                _ip("-n", hub, "link", "set", f"v{k}", "up")
                _ip("-n", ns, "addr", "add", f"{self.addr(host)}/24", "dev", "eth0")
                _ip("-n", ns, "link", "set", "eth0", "up")
        except BaseException:
            self.close()
            raise
        return self

    def _add(self, ns: str) -> None:
        _ip("netns", "add", ns)
        self._created.append(ns)
        _ip("-n", ns, "link", "set", "lo", "up")

    def popen(self, host: str, argv: list[str], **kwargs) -> subprocess.Popen:
        """Start argv inside `host`, in its own process group (so `close` kills its children too)."""
        proc = subprocess.Popen(["ip", "netns", "exec", self.ns(host), *argv], start_new_session=True, **kwargs)
        self._procs.append(proc)
        return proc

    def run(self, host: str, argv: list[str], timeout: float = 30, **kwargs) -> subprocess.CompletedProcess:
        return subprocess.run(["ip", "netns", "exec", self.ns(host), *argv], timeout=timeout, **kwargs)

    def stop(self, proc: subprocess.Popen, timeout: float = 5.0) -> int | None:
        """SIGTERM the process group, then SIGKILL after `timeout`; returns the exit code."""
        return stop_process_group(proc, timeout)

    def close(self) -> None:
        for proc in self._procs:
            self.stop(proc, timeout=3.0)
        self._procs.clear()
        for ns in reversed(self._created):
            for _ in range(20):  # a namespace busy with a dying process may need a moment
                if _ip("netns", "del", ns, check=False).returncode == 0:
                    break
                time.sleep(0.05)
        self._created.clear()

    def __exit__(self, *exc) -> None:
        self.close()
