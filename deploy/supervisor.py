"""The one supervisor of HNRN's service processes: spawn, watch, restart with back-off, stop in order.

Used by `hnrn launch`, the netns demo, `hnrn bench soak` and the fault tests (`tools.faults`),
so what the tests break is what users run.

- Every child is a fresh interpreter (`python -m services.main ROLE ...` through `subprocess`,
  never fork: a Zenoh session does not survive fork), in a process group of its own (a signal
  for one child reaches nothing else; Ctrl-C at the terminal reaches only the supervising
  process, which then stops the children in order). Each child gets HNRN_PARENT_PID, and
  `services.main` asks Linux for a SIGTERM when its parent dies (PR_SET_PDEATHSIG): a SIGKILLed
  supervisor leaves no orphan. Linux ties that signal to the spawning *thread*, so children are
  spawned, and restarted, from the thread that calls `poll()`, never from a helper thread.
- `poll()` notices deaths. A child whose role is in `respawn` is started again after an
  exponential back-off (`RestartPolicy`: 0.5 s, doubling, at most 8 s; back to 0.5 s after a
  run of `healthy_s`), at most `budget` times in `window_s`; past that it is given up with one
  line. Every death, restart and give-up is a `Death` in `deaths` and goes to `on_event`.
- `stop(roles)` sends SIGTERM to the group of each child, waits up to the timeout, then SIGUSR1
  (a service dumps its threads' stacks to its log, see `services.main`) and after
  `STACK_DUMP_WAIT_S` SIGKILL. `shutdown()` stops agents and learner, then the worlds, then the
  recorder and Foxglove bridge (so they record to the end), then the router.
- CPU, RSS and children are read with psutil.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import psutil

REPO = Path(__file__).resolve().parent.parent
STACK_DUMP_WAIT_S = 1.0
"""How long a hung child gets to write its stacks (SIGUSR1) before the SIGKILL."""
SHUTDOWN_ORDER = (("agent", "learner", "ros2"), ("world",), ("recorder", "foxglove"), ("router",))
STOP_TIMEOUT_S = {"recorder": 15.0, "foxglove": 15.0}
"""Seconds a role gets between SIGTERM and SIGUSR1 (5 s for the others): a recorder finishes its file."""


@dataclass
class RestartPolicy:
    first_delay_s: float = 0.5
    max_delay_s: float = 8.0
    budget: int = 5
    """Restarts allowed within `window_s`; one more death and the process is given up."""
    window_s: float = 60.0
    healthy_s: float = 10.0
    """A child that ran this long before dying is restarted after `first_delay_s` again."""

    def delay(self, consecutive: int) -> float:
        """Back-off before restart number `consecutive` (1 = the first after a healthy run)."""
        return min(self.max_delay_s, self.first_delay_s * 2.0 ** max(0, consecutive - 1))


@dataclass
class Death:
    """One unexpected exit of a child (never an exit the supervisor asked for)."""

    role: str
    name: str
    pid: int
    returncode: int
    at_s: float
    """Seconds since the supervisor started."""
    action: str = "none"
    """What followed: "restart" (in `delay_s`), "given_up" (restart budget spent) or "none"."""
    delay_s: float | None = None
    robot: str = ""
    wall_ns: int = 0
    """When it was noticed (ns since the epoch)."""
    note: str = ""

    @property
    def how(self) -> str:
        if self.returncode < 0:
            try:
                return f"killed by {signal.Signals(-self.returncode).name}"
            except ValueError:
                return f"killed by signal {-self.returncode}"
        return f"exit code {self.returncode}"

    def line(self) -> str:
        who = f"{self.role} {self.name}" + (f" ({self.robot})" if self.robot and self.robot not in self.name else "")
        then = {"restart": f", restarted after {self.delay_s or 0:g} s", "given_up": f"; {self.note}"}
        return f"{who} pid {self.pid} died at +{self.at_s:.1f} s, {self.how}{then.get(self.action, '')}"

    def as_dict(self) -> dict:
        return {"role": self.role, "name": self.name, "robot": self.robot, "pid": self.pid,
                "returncode": self.returncode, "how": self.how, "at_s": round(self.at_s, 2), "action": self.action,
                "delay_s": self.delay_s, "wall_ns": self.wall_ns, "line": self.line()}


@dataclass
class Child:
    name: str
    role: str
    argv: list[str] | Callable[[int], list[str]]
    """`services.main` arguments, or a function of the start number (1, 2, ...) giving them."""
    cpu: int | None = None
    prefix: list[str] = field(default_factory=list)
    """Command words before the interpreter (e.g. `ip netns exec NS`)."""
    robot: str = ""
    proc: subprocess.Popen | None = None
    starts: int = 0
    started_at: float = 0.0
    restart_at: float | None = None
    consecutive: int = 0
    recent: list[float] = field(default_factory=list)
    given_up: bool = False
    """No restart will follow (budget spent, or its role is not restarted)."""
    expected_exit: bool = False
    """The supervisor stopped it (or was told it ends by itself): its exit is not a death."""
    pids: list[int] = field(default_factory=list)
    _ps: psutil.Process | None = None

    @property
    def pid(self) -> int | None:
        return self.proc.pid if self.proc is not None else None

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def ps(self) -> psutil.Process | None:
        if not self.alive():
            return None
        if self._ps is None or self._ps.pid != self.proc.pid:
            try:
                self._ps = psutil.Process(self.proc.pid)
            except psutil.Error:
                return None
        return self._ps


def agent_cpus(n_agents: int) -> list[int | None]:
    """The CPU each agent is pinned to: round robin over the CPUs this process may use.

    Why: the world wakes every agent at once each tick. Left to itself, Linux places the woken
    agents on whichever core is idle, so when another process holds one core (a training run
    beside the demo) nearly all of them queue on the other one and latency doubles. Measured
    with 32 agents on 2 cores beside one training process (nice 10): realtime latency p99 34-43
    ms unpinned, 23 ms pinned; the agents' CPU per step is the same. None: pinning not possible
    (one CPU only)."""
    try:
        cpus = sorted(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return [None] * n_agents
    if len(cpus) < 2:
        return [None] * n_agents
    return [cpus[i % len(cpus)] for i in range(n_agents)]


def pin(pid: int, cpu: int | None) -> None:
    if cpu is None:
        return
    try:
        os.sched_setaffinity(pid, {cpu})
    except OSError:  # gone already, or the CPU taken away meanwhile: run unpinned
        pass


def signal_group(proc: subprocess.Popen, sig: int) -> None:
    """Send `sig` to the child's whole group; a group already gone is not an error."""
    try:
        os.killpg(proc.pid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def stop_processes(procs: list[subprocess.Popen], timeout_s: float) -> None:
    """SIGTERM each group, wait up to `timeout_s` for all, then SIGUSR1 to the ones still there
    (a stack dump into their logs), then SIGKILL their groups; returns when all are reaped."""
    live = [p for p in procs if p.poll() is None]
    for p in live:
        signal_group(p, signal.SIGTERM)
    deadline = time.monotonic() + timeout_s
    for p in live:
        try:
            p.wait(max(0.01, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass
    hung = [p for p in live if p.poll() is None]
    for p in hung:
        try:
            os.kill(p.pid, signal.SIGUSR1)
        except ProcessLookupError:
            pass
    deadline = time.monotonic() + STACK_DUMP_WAIT_S
    for p in hung:
        try:
            p.wait(max(0.01, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass
    for p in procs:
        if p.poll() is None:
            signal_group(p, signal.SIGKILL)
            p.wait()


def stop_process_group(proc: subprocess.Popen, timeout_s: float) -> int | None:
    """`stop_processes` for one child; returns its exit code."""
    stop_processes([proc], timeout_s)
    return proc.returncode


def one_blas_thread(env: dict) -> dict:
    """`env` with BLAS and OpenMP at one thread unless it says otherwise: dozens of processes
    share two cores, and idle BLAS threads spin (the learner sets torch's own thread count)."""
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        env.setdefault(var, "1")
    return env


def child_env(extra: dict | None = None) -> dict:
    env = one_blas_thread(dict(os.environ, HNRN_PARENT_PID=str(os.getpid()), PYTHONUNBUFFERED="1"))
    env.update(extra or {})
    return env


class Supervisor:
    """Children of this process; see the module docstring. Not thread-safe: one thread drives it."""

    def __init__(self, log_dir: Path, respawn: tuple[str, ...] = (), policy: RestartPolicy | None = None,
                 env: dict | None = None, on_event: Callable[[str, Child, Death | None], None] | None = None,
                 out=sys.stderr, prog: str = "hnrn launch"):
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.respawn = set(respawn)
        self.policy = policy or RestartPolicy()
        self.env = env or {}
        self.on_event = on_event
        self.out = out
        self.prog = prog
        self.children: dict[str, Child] = {}
        self.deaths: list[Death] = []
        self.t0 = time.monotonic()
        self._logs: list = []
        self.closed = False

    # -- starting ----------------------------------------------------------------------------
    def spawn(self, role: str, name: str, argv, cpu: int | None = None, prefix: list[str] | None = None,
              robot: str = "") -> Child:
        """Start a child (replacing a dead one of the same name); `argv` as `Child.argv`."""
        old = self.children.get(name)
        if old is not None and old.alive():
            raise RuntimeError(f"{name} is still running (pid {old.pid})")
        c = old or Child(name, role, argv, cpu, list(prefix or []), robot)
        c.argv, c.role = argv, role
        c.expected_exit = False
        c.given_up = False
        c.restart_at = None
        self.children[name] = c
        self._start(c)
        return c

    def _start(self, c: Child) -> None:
        c.starts += 1
        argv = c.argv(c.starts) if callable(c.argv) else c.argv
        log = open(self.log_dir / f"{c.name}.log", "ab")
        self._logs.append(log)
        if c.starts > 1:
            log.write(f"--- {self.prog}: start {c.starts} of {c.name} ---\n".encode())
            log.flush()
        cmd = [*c.prefix, sys.executable, "-m", "services.main", *argv]
        c.proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                                  env=child_env(self.env), start_new_session=True, cwd=str(REPO))
        # From here, not in the child (no preexec_fn: this process has Zenoh's threads): the new
        # interpreter needs ~50 ms before it starts a thread, and its threads inherit this.
        pin(c.proc.pid, c.cpu)
        c.started_at = time.monotonic()
        c.pids.append(c.proc.pid)
        c._ps = None

    # -- watching ----------------------------------------------------------------------------
    def poll(self) -> list[Death]:
        """Notice deaths since the last call, start the restarts that are due; returns the new deaths."""
        new = []
        now = time.monotonic()
        for c in list(self.children.values()):
            if c.restart_at is not None:
                if now >= c.restart_at and not self.closed:
                    c.restart_at = None
                    self._start(c)
                    if self.on_event:
                        self.on_event("restarted", c, None)
                continue
            if c.proc is None or c.expected_exit or c.given_up or c.proc.poll() is None:
                continue
            rc = c.proc.returncode
            if rc == 0 and c.role == "world":
                c.expected_exit = True  # a world that finished its episodes
                continue
            d = Death(c.role, c.name, c.proc.pid, rc, now - self.t0, robot=c.robot, wall_ns=time.time_ns())
            if c.role in self.respawn and not self.closed:
                c.recent = [t for t in c.recent if now - t < self.policy.window_s]
                if len(c.recent) >= self.policy.budget:
                    d.action = "given_up"
                    d.note = (f"gave up on {c.name}: it died {len(c.recent) + 1} times in {self.policy.window_s:g} s "
                              f"(restart budget {self.policy.budget}); see {self.log_dir / (c.name + '.log')}")
                    c.given_up = True
                else:
                    c.consecutive = 1 if now - c.started_at >= self.policy.healthy_s else c.consecutive + 1
                    d.action, d.delay_s = "restart", self.policy.delay(c.consecutive)
                    c.recent.append(now)
                    c.restart_at = now + d.delay_s
            else:
                c.given_up = True  # not restarted: its death is recorded once
            self.deaths.append(d)
            new.append(d)
            if self.on_event:
                self.on_event("died", c, d)
        return new

    def of_role(self, *roles: str) -> list[Child]:
        return [c for c in self.children.values() if c.role in roles]

    def alive(self, name: str) -> bool:
        return self.children[name].alive()

    def restarting(self) -> list[Child]:
        return [c for c in self.children.values() if c.restart_at is not None]

    def kill(self, name: str, sig: int = signal.SIGKILL) -> None:
        """Signal one child's group (what a crash or `kill -9` of the service does)."""
        c = self.children[name]
        if c.alive():
            signal_group(c.proc, sig)
            if sig == signal.SIGKILL:
                c.proc.wait()

    def wait(self, name: str, timeout_s: float) -> int:
        return self.children[name].proc.wait(timeout_s)

    def log_tail(self, name: str, lines: int = 12) -> str:
        try:
            text = (self.log_dir / f"{name}.log").read_text(errors="replace").strip().splitlines()
        except OSError:
            return ""
        return "\n".join(text[-lines:])

    # -- measuring ---------------------------------------------------------------------------
    def rss_mb(self, name: str) -> float | None:
        p = self.children[name].ps()
        try:
            return p.memory_info().rss / 2**20 if p is not None else None
        except psutil.Error:
            return None

    def cpu_s(self, name: str) -> float | None:
        """User + system CPU seconds of a live child."""
        p = self.children[name].ps()
        try:
            if p is None:
                return None
            t = p.cpu_times()
            return t.user + t.system
        except psutil.Error:
            return None

    def descendants(self) -> list[int]:
        """Pids of every live process under this one (the children and whatever they started)."""
        try:
            return [p.pid for p in psutil.Process().children(recursive=True) if p.status() != psutil.STATUS_ZOMBIE]
        except psutil.Error:
            return []

    def all_pids(self) -> list[int]:
        return [pid for c in self.children.values() for pid in c.pids]

    # -- stopping ----------------------------------------------------------------------------
    def stop(self, roles: tuple[str, ...] | str, timeout_s: float | None = None) -> None:
        """Stop every child of these roles (or the one child of that name) and cancel their restarts."""
        group = [self.children[roles]] if isinstance(roles, str) else self.of_role(*roles)
        for c in group:
            c.expected_exit = True
            c.restart_at = None
        procs = [c.proc for c in group if c.proc is not None]
        if not procs:
            return
        t = timeout_s if timeout_s is not None else max(STOP_TIMEOUT_S.get(c.role, 5.0) for c in group)
        stop_processes(procs, t)

    def stop_one(self, name: str, timeout_s: float | None = None) -> int | None:
        self.stop(name, timeout_s)
        p = self.children[name].proc
        return p.returncode if p is not None else None

    def shutdown(self) -> None:
        """Agents and learner, then worlds, then recorder and Foxglove, then router; SIGKILL leftovers."""
        self.closed = True
        try:
            for roles in SHUTDOWN_ORDER:
                self.stop(roles)
            self.stop(tuple({c.role for c in self.children.values()}))  # any other role
        finally:
            for c in self.children.values():
                if c.proc is not None and c.proc.poll() is None:
                    signal_group(c.proc, signal.SIGKILL)
                    c.proc.wait()
            for log in self._logs:
                log.close()
            self._logs.clear()

    def __enter__(self) -> "Supervisor":
        return self

    def __exit__(self, *exc) -> None:
        self.shutdown()
