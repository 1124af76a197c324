"""`hnrn launch`: router, world(s), one agent process per robot, recorder and learner on this host.

Every child is a fresh interpreter (`subprocess`, never fork: a Zenoh session does not survive
fork) started as `python -m services.main ROLE ...`, all in one process group of their own, each
tied to the launcher with PR_SET_PDEATHSIG. Whatever ends the run (success, a child failing,
Ctrl-C, SIGTERM) goes through `Supervisor.shutdown`: agents and learner first, then the world,
then the recorder (so it records to the end and finishes its file), then the router, SIGKILL
for anything still there after a grace period. If the launcher itself is SIGKILLed, the
kernel SIGTERMs the children.

One Zenoh config for all: the router listens on tcp/127.0.0.1:<free port>, every service
connects to it as a client, multicast and gossip scouting off.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from hnrn_core.errors import UserError

WORLD_SEED_STRIDE = 10007
"""World j of a scale-out run uses seed + j * stride (episodes then add their index)."""


@dataclass
class LaunchConfig:
    scenario: str = "circle-4"
    agents: int | None = None
    """Robots per world; must match the scenario's count (or complete a family name: circle + 16)."""
    mode: str = "lockstep"
    learn: bool = False
    record: str | None = None
    seed: int = 0
    backend: str = "fast"
    episodes: int = 1
    max_steps: int | None = None
    policy: str = "hnrn"
    policy_options: dict = field(default_factory=dict)
    worlds: int = 1
    """Scale-out: this many world services (w0, w1, ...) with their own agents, one learner."""
    foxglove: bool = False
    foxglove_port: int = 8765
    progress: bool = True
    log_dir: str | None = None
    learner_args: list[str] = field(default_factory=list)
    startup_timeout_s: float = 60.0
    duration_s: float | None = None
    """Stop the run after this long (training with episodes=0)."""
    extra_world_args: list[str] = field(default_factory=list)
    pin_agents: bool = True
    """Pin agent i to CPU i mod n (see `agent_cpus`)."""


@dataclass
class LaunchResult:
    returncode: int
    worlds: list[dict]
    startup_s: float | None
    wall_s: float
    agent_rss_mb: float | None
    record: str | None
    log_dir: str
    learner: dict | None = None
    experience_per_s: float | None = None
    """Transitions per second that reached the learner (its own count)."""
    pids: list[int] = field(default_factory=list)
    """Every child's pid (all gone when `launch` returns)."""
    cpu_s_by_role: dict = field(default_factory=dict)
    """CPU seconds used by the live children of each role when the worlds finished."""


def resolve_scenario(scenario: str, agents: int | None) -> tuple[str, int]:
    from hnrn_core.scenarios import FAMILIES, parse_name

    if agents is not None and agents < 1:
        raise UserError(f"--agents must be >= 1, got {agents}")
    if scenario in FAMILIES:
        if agents is None:
            raise UserError(f"scenario family {scenario!r} needs --agents N (or pass {scenario}-N)")
        scenario = f"{scenario}-{agents}"
    _, n = parse_name(scenario)
    if agents is not None and agents != n:
        raise UserError(f"scenario {scenario} has {n} robots but --agents is {agents}: pass --agents {n} "
                        f"or --scenario {scenario.rpartition('-')[0]}-{agents}")
    return scenario, n


def resolve_policy(policy: str, options: dict) -> tuple[str, dict, str | None]:
    """HNRN needs trained weights; until they exist the target controller stands in, said loudly."""
    if policy != "hnrn":
        return policy, options, None
    from hnrn_core.policies.hnrn import WEIGHTS_DIR

    where = Path(options.get("weights_dir") or WEIGHTS_DIR)
    missing = [f for f in ("actor.npz", "hmm.npz") if not (where / f).exists()]
    if missing:
        return "target", {}, f"HNRN weights {', '.join(missing)} missing in {where}: agents run the target controller"
    return policy, options, None


def cpu_s(pid: int) -> float | None:
    """User + system CPU seconds of a live process."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def rss_mb(pid: int) -> float | None:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


class AgentRss:
    """The largest RSS seen over the agents, read `per_call` agents per call, in turn (32 agents,
    4 per 0.1 s pass of the supervision loop: each every 0.8 s). Why not all at once: reading
    32 /proc files is ~1 ms of CPU, and once a second that landed inside the window in which
    the agents answer a realtime tick."""

    def __init__(self, per_call: int = 4):
        self.per_call = per_call
        self.turn = 0
        self.max_mb: float | None = None

    def sample(self, pids: list[int]) -> None:
        chunk = pids[self.turn:self.turn + self.per_call]
        self.turn = self.turn + self.per_call if self.turn + self.per_call < len(pids) else 0
        for pid in chunk:
            r = rss_mb(pid)
            if r is not None:
                self.max_mb = r if self.max_mb is None else max(self.max_mb, r)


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


def _pin(pid: int, cpu: int | None) -> None:
    if cpu is None:
        return
    try:
        os.sched_setaffinity(pid, {cpu})
    except OSError:  # gone already, or the CPU taken away meanwhile: run unpinned
        pass


class Supervisor:
    """Children in one process group; ordered, bounded shutdown."""

    def __init__(self, log_dir: Path):
        self.log_dir = log_dir
        self.procs: list[tuple[str, str, subprocess.Popen]] = []  # (role, name, proc)
        self.pgid: int | None = None
        self._logs = []

    def spawn(self, role: str, name: str, argv: list[str], cpu: int | None = None) -> subprocess.Popen:
        env = dict(os.environ, HNRN_PARENT_PID=str(os.getpid()), PYTHONUNBUFFERED="1")
        # One BLAS thread per process: dozens of processes share two cores, and idle BLAS
        # threads spin (the learner sets torch's own thread count).
        for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            env.setdefault(var, "1")
        log = open(self.log_dir / f"{name}.log", "wb")
        self._logs.append(log)
        cmd = [sys.executable, "-m", "services.main", *argv]
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT, env=env,
                                process_group=0 if self.pgid is None else self.pgid,
                                cwd=str(Path(__file__).resolve().parent.parent))
        # From here, not in the child (no preexec_fn: this process has Zenoh's threads): the new
        # interpreter needs ~50 ms before it starts a thread, and its threads inherit this.
        _pin(proc.pid, cpu)
        if self.pgid is None:
            self.pgid = proc.pid
        self.procs.append((role, name, proc))
        return proc

    def of_role(self, *roles: str) -> list[tuple[str, str, subprocess.Popen]]:
        return [p for p in self.procs if p[0] in roles]

    def failed(self, roles: tuple[str, ...]) -> tuple[str, int] | None:
        for role, name, p in self.of_role(*roles):
            rc = p.poll()
            if rc is not None and rc != 0:
                return name, rc
        return None

    def log_tail(self, name: str, lines: int = 12) -> str:
        try:
            text = (self.log_dir / f"{name}.log").read_text(errors="replace").strip().splitlines()
        except OSError:
            return ""
        return "\n".join(text[-lines:])

    def stop(self, roles: tuple[str, ...], timeout_s: float) -> None:
        group = [p for r, _, p in self.procs if r in roles and p.poll() is None]
        for p in group:
            try:
                p.send_signal(signal.SIGTERM)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + timeout_s
        for p in group:
            try:
                p.wait(timeout=max(0.05, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()

    def shutdown(self) -> None:
        """Agents and learner, then worlds, then recorder, then router; SIGKILL leftovers."""
        try:
            self.stop(("agent", "learner"), 5.0)
            self.stop(("world",), 5.0)
            self.stop(("recorder", "foxglove"), 15.0)
            self.stop(("router",), 5.0)
        finally:
            if self.pgid is not None:
                try:
                    os.killpg(self.pgid, signal.SIGKILL)
                except (ProcessLookupError, PermissionError):
                    pass
            for _, _, p in self.procs:
                if p.poll() is None:
                    p.kill()
                p.wait()
            for log in self._logs:
                log.close()


class Monitor:
    """The launcher's own Zenoh client: clock for progress, liveliness for the startup time."""

    def __init__(self, session, worlds: list[str], n_agents: int, clock: bool = True):
        """`clock` False: no clock subscription (nothing shows progress). Why: the clock comes
        every tick, inside the window in which the agents answer; each sample is a cold wake-up
        of this process (Zenoh's threads, then a Python callback) on the same 2 cores."""
        import zenoh

        from services import messages as msg

        self.msg = msg
        self.expected = {(w, msg.robot_name(i)) for w in worlds for i in range(n_agents)}
        self.live: set[tuple[str, str]] = set()
        self.all_live_at: float | None = None
        self.clock: dict[str, tuple[int, int, bool]] = {}
        self.lock = threading.Lock()
        self._zenoh = zenoh
        self.subs = [session.liveliness().declare_subscriber("hnrn/*/*/alive", self._on_alive, history=True)]
        for w in worlds if clock else ():
            self.subs.append(session.declare_subscriber(msg.world_key(w, "clock"), self._on_clock))

    def _on_alive(self, sample) -> None:
        parts = str(sample.key_expr).split("/")
        who = (parts[1], parts[2])
        with self.lock:
            if sample.kind == self._zenoh.SampleKind.PUT:
                self.live.add(who)
                if self.all_live_at is None and self.expected <= self.live:
                    self.all_live_at = time.monotonic()
            else:
                self.live.discard(who)

    def _on_clock(self, sample) -> None:
        try:
            c = self.msg.decode_clock(sample.payload.to_bytes(), str(sample.key_expr))
        except self.msg.DecodeError:
            return
        with self.lock:
            self.clock[str(sample.key_expr).split("/")[1]] = (c.episode, c.step, c.done)


def _world_argv(cfg: LaunchConfig, world: str, seed: int, endpoint: str, result: Path) -> list[str]:
    argv = ["world", "--world", world, "--scenario", cfg.scenario, "--seed", str(seed), "--mode", cfg.mode,
            "--episodes", str(cfg.episodes), "--backend", cfg.backend, "--connect", endpoint, "--result", str(result),
            "--startup-timeout", str(cfg.startup_timeout_s)]
    if cfg.max_steps is not None:
        argv += ["--max-steps", str(cfg.max_steps)]
    if cfg.record:
        argv += ["--wait-for", "recorder"]
    if cfg.learn:  # the learner imports torch: the first experience must not find nobody listening
        argv += ["--wait-for", "learner"]
    return argv + list(cfg.extra_world_args)


def launch(cfg: LaunchConfig, out=sys.stderr) -> LaunchResult:
    """Run the whole system once; always leaves no process behind."""
    from services.transport import ZenohConfig, free_port, open_session, wait_for_port

    cfg.scenario, n = resolve_scenario(cfg.scenario, cfg.agents)
    if cfg.worlds < 1:
        raise UserError(f"--worlds must be >= 1, got {cfg.worlds}")
    if cfg.mode not in ("lockstep", "realtime"):
        raise UserError(f"unknown mode {cfg.mode!r}: use lockstep or realtime")
    log_dir = Path(cfg.log_dir or tempfile.mkdtemp(prefix="hnrn-launch-"))
    log_dir.mkdir(parents=True, exist_ok=True)
    policy, policy_options, warning = resolve_policy(cfg.policy, cfg.policy_options)
    learner_args = list(cfg.learner_args)
    if cfg.learn and cfg.policy == "hnrn" and policy != "hnrn":
        # Learning without a trained actor: agents and learner start from DDPG's initial actor.
        from deploy.train_distributed import initial_weights

        init = initial_weights(log_dir, cfg.seed)
        policy, policy_options = "hnrn", {**cfg.policy_options, "weights_dir": str(init)}
        learner_args += ["--init-actor", str(init / "actor.npz")]
        warning = f"no trained actor: agents and learner start from DDPG's initial actor ({init})"
    elif cfg.learn and policy == "hnrn" and "--init-actor" not in learner_args:
        from hnrn_core.policies.hnrn import WEIGHTS_DIR

        # The learner continues from the actor the agents start with (unless it has a checkpoint).
        learner_args += ["--init-actor", str(Path(policy_options.get("weights_dir") or WEIGHTS_DIR) / "actor.npz")]
    if warning:
        print(f"hnrn launch: {warning}", file=out)
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    worlds = [f"w{j}" for j in range(cfg.worlds)]
    sup = Supervisor(log_dir)
    t0 = time.monotonic()
    previous = _sigterm_as_interrupt()
    rc = 1
    results: list[dict] = []
    max_rss = None
    monitor = None
    interrupted = False
    cpu_by_role: dict = {}
    try:
        sup.spawn("router", "router", ["router", "--listen", endpoint])
        if not wait_for_port("127.0.0.1", port, 10.0):
            raise UserError(f"the zenoh router did not come up on {endpoint}: see {log_dir}/router.log")
        zc = ZenohConfig(mode="client", connect=[endpoint])
        with open_session(zc) as session:
            monitor = Monitor(session, worlds, n, clock=cfg.progress)
            if cfg.record:
                Path(cfg.record).parent.mkdir(parents=True, exist_ok=True)
                sup.spawn("recorder", "recorder", ["recorder", "--output", str(cfg.record), "--world", ",".join(worlds),
                                                   "--connect", endpoint])
            if cfg.foxglove:
                sup.spawn("foxglove", "foxglove", ["foxglove", "--port", str(cfg.foxglove_port), "--connect", endpoint])
                print(f"hnrn launch: Foxglove live view on ws://127.0.0.1:{cfg.foxglove_port} "
                      f"(layout deploy/foxglove/hnrn-layout.json)", file=out)
            if cfg.learn:
                sup.spawn("learner", "learner", ["learner", "--connect", endpoint, "--worlds", ",".join(worlds), "--result",
                                                 str(log_dir / "learner-result.json"), *learner_args])
            # Agents first: the world's numba laser import would slow their start.
            agent_argv = ["--policy", policy, "--policy-options", json.dumps(policy_options), "--connect", endpoint]
            if cfg.learn:
                agent_argv.append("--learn")
            cpus = agent_cpus(len(worlds) * n) if cfg.pin_agents else [None] * (len(worlds) * n)
            for j, w in enumerate(worlds):
                for i in range(n):
                    sup.spawn("agent", f"{w}-robot{i}", ["agent", "--world", w, "--robot", f"robot{i}", *agent_argv],
                              cpu=cpus[j * n + i])
            result_files = {}
            for j, w in enumerate(worlds):
                result_files[w] = log_dir / f"{w}-result.json"
                sup.spawn("world", w, _world_argv(cfg, w, cfg.seed + j * WORLD_SEED_STRIDE, endpoint, result_files[w]))
            rc, max_rss = _supervise(cfg, sup, monitor, worlds, n, t0, out)
            for role, _, p in sup.procs:
                c = cpu_s(p.pid) if p.poll() is None else None
                if c is not None:
                    cpu_by_role[role] = cpu_by_role.get(role, 0.0) + c
            for w in worlds:
                if result_files[w].exists():
                    results.append(json.loads(result_files[w].read_text()))
    except KeyboardInterrupt:
        interrupted = True
        rc = 130
        print("hnrn launch: interrupted, stopping every process", file=out)
    finally:
        sup.shutdown()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    if interrupted:
        raise KeyboardInterrupt
    startup = (monitor.all_live_at - t0) if monitor and monitor.all_live_at else None
    learner = None
    lr = log_dir / "learner-result.json"
    if lr.exists():
        learner = json.loads(lr.read_text())
    exp_rate = learner.get("experience_per_s") if learner else None
    return LaunchResult(rc, results, startup, time.monotonic() - t0, max_rss, cfg.record, str(log_dir), learner, exp_rate,
                        [p.pid for _, _, p in sup.procs], cpu_by_role)


def _sigterm_as_interrupt():
    """SIGTERM to the launcher takes the same orderly path as Ctrl-C."""
    def handler(signum, frame):
        raise KeyboardInterrupt

    try:
        return signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread
        return None


def _supervise(cfg: LaunchConfig, sup: Supervisor, monitor: Monitor, worlds, n, t0, out) -> tuple[int, float | None]:
    bar = None
    if cfg.progress:
        from tqdm import tqdm

        total = None if cfg.episodes != 1 else (cfg.max_steps or 600)
        bar = tqdm(total=total, desc=f"{cfg.scenario} {cfg.mode}", unit="step", file=out, leave=False)
    rss = AgentRss()
    shown = 0
    try:
        while True:
            failed = sup.failed(("router", "agent", "recorder", "learner", "world", "foxglove"))
            if failed:
                name, code = failed
                print(f"hnrn launch: {name} exited with code {code}; last lines of its log:\n{sup.log_tail(name)}", file=out)
                return 1, rss.max_mb
            if all(p.poll() is not None for _, _, p in sup.of_role("world")):
                return 0, rss.max_mb
            if cfg.duration_s is not None and time.monotonic() - t0 > cfg.duration_s:
                sup.stop(("world",), 10.0)
                return 0, rss.max_mb
            if monitor.all_live_at is not None:
                rss.sample([p.pid for _, _, p in sup.of_role("agent")])
            if bar is not None:
                with monitor.lock:
                    steps = sum(s for _, s, _ in monitor.clock.values()) // max(1, len(worlds))
                    live = len(monitor.live & monitor.expected)
                if steps > shown:
                    bar.update(steps - shown)
                    shown = steps
                bar.set_postfix_str(f"live {live}/{len(monitor.expected)}", refresh=False)
            time.sleep(0.1)
    finally:
        if bar is not None:
            bar.close()


def summary_lines(res: LaunchResult) -> list[str]:
    lines = []
    for w in res.worlds:
        for ep in w["episodes"]:
            m = ep["metrics"]
            sps = ep["steps"] / ep["wall_s"] if ep["wall_s"] > 0 else float("nan")
            lines.append(f"{w['world']} episode {ep['episode']} seed {ep['seed']}: success={m['success']} "
                         f"robot_success={m['robot_success_rate']:.3f} collision_rate={m['collision_rate']:.3f} "
                         f"steps={ep['steps']} time_spent_s={m['time_spent_s']:.1f} lost={ep['lost']} "
                         f"({sps:.1f} steps/s)")
        lat = w.get("latency_ms_p50")
        if lat is not None:
            lines.append(f"{w['world']} scan->cmd latency p50 {lat:.2f} ms p99 {w['latency_ms_p99']:.2f} ms, "
                         f"deadline misses {w['deadline_misses']}")
    if res.startup_s is not None:
        lines.append(f"all agents live after {res.startup_s:.2f} s; max agent RSS "
                     f"{res.agent_rss_mb:.1f} MB" if res.agent_rss_mb else f"all agents live after {res.startup_s:.2f} s")
    if res.experience_per_s:
        lines.append(f"experience {res.experience_per_s:.0f} transitions/s")
    if res.record:
        lines.append(f"recording: {res.record}")
    lines.append(f"logs: {res.log_dir}")
    return lines


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", default="circle-4", help="scenario, e.g. circle-16 (or a family with --agents)")
    parser.add_argument("--agents", type=int, default=None, help="robots = agent processes per world")
    parser.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep",
                        help="lockstep: step when every command is in (deterministic); realtime: 10 Hz with a 0.3 s watchdog")
    parser.add_argument("--learn", action="store_true", help="agents publish experience, a learner trains and publishes weights")
    parser.add_argument("--record", default=None, metavar="FILE.mcap", help="record every message to this MCAP file")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--backend", choices=("fast", "pybullet"), default="fast")
    parser.add_argument("--episodes", type=int, default=1, help="episodes per world (0 = until --duration)")
    parser.add_argument("--max-steps", type=int, default=None, help="step cap per episode (default 600 = 60 s)")
    parser.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    parser.add_argument("--policy", default="hnrn", help="agent method (default hnrn)")
    parser.add_argument("--worlds", type=int, default=1, help="world services feeding one learner (scale-out)")
    parser.add_argument("--foxglove", action="store_true", help="also serve the live run to Foxglove on ws://127.0.0.1:8765")
    parser.add_argument("--log-dir", default=None, help="children's logs (default a temporary directory)")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument("--no-progress", action="store_true")
    parser.add_argument("--no-pin-agents", action="store_true",
                        help="let Linux place the agent processes (default: agent i pinned to CPU i mod n, so agents "
                             "woken together spread over every core even when another process holds one)")


def config_from_args(args) -> LaunchConfig:
    if args.episodes < 0:
        raise UserError(f"--episodes must be >= 0, got {args.episodes}")
    if args.episodes == 0 and args.duration is None:
        raise UserError("--episodes 0 runs forever: pass --duration SECONDS")
    return LaunchConfig(scenario=args.scenario, agents=args.agents, mode=args.mode, learn=args.learn, record=args.record,
                        seed=args.seed, backend=args.backend, episodes=args.episodes, max_steps=args.max_steps,
                        policy=args.policy, worlds=args.worlds, foxglove=args.foxglove, log_dir=args.log_dir,
                        progress=not args.no_progress, duration_s=args.duration, pin_agents=not args.no_pin_agents)


def run(args) -> int:
    res = launch(config_from_args(args))
    if args.json:
        print(json.dumps(asdict(res), default=str))
    else:
        for line in summary_lines(res):
            print(line)
    return res.returncode
