"""`hnrn launch`: router, world(s), one agent process per robot, recorder and learner on this host.

The processes are children of `deploy.supervisor.Supervisor` (fresh interpreters, each in its
own process group, each tied to the launcher with PR_SET_PDEATHSIG; stopped in order: agents and
learner, worlds, recorder, router; SIGTERM, then SIGUSR1 for a stack dump, then SIGKILL).

One robot's failure never stops the fleet. A dead agent: the world marks its robot lost and
holds it still, the others drive on, the episode completes. A dead recorder, learner or
Foxglove bridge: the run goes on without it. With `--respawn` each of these is started again
with exponential back-off (0.5 s doubling to 8 s, at most 5 restarts a minute, then given up);
a restarted agent rejoins and its robot drives again, a restarted recorder writes a new file
(RUN.1.mcap, ...) that starts where its predecessor's last flushed chunk ended. Every death and
restart is printed as it happens, published as an event on `hnrn/<world>/events` (so it is in
the recording) and listed in the summary; the exit code is then `EXIT_COMPLETED_WITH_FAILURES`.
A dead world or router ends the run (exit 1), with or without `--respawn`: the world holds the
episode's state, and every session's link goes through the router.

One Zenoh config for all: the router listens on tcp/127.0.0.1:<free port> (and on `--listen`
endpoints, for services on other hosts: a learner there with `--no-local-learner`), every
service connects to it as a client, multicast and gossip scouting off.
"""

from __future__ import annotations

import json
import signal
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import psutil

from deploy.launch_summary import summary_lines  # noqa: F401  (the launcher's report, imported from here too)
from deploy.supervisor import Death, RestartPolicy, Supervisor, agent_cpus  # noqa: F401  (agent_cpus: used here and by the soak)
from hnrn_core.errors import UserError

EXIT_OK = 0
EXIT_FAILED = 1
"""A world or the router died, or a world failed: the run's result is incomplete."""
EXIT_COMPLETED_WITH_FAILURES = 3
"""Every world completed its episodes, but some other process died on the way (see the summary)."""
EXIT_INTERRUPTED = 130
RESPAWNED_ROLES = ("agent", "learner", "recorder", "foxglove")
FATAL_ROLES = ("world", "router")

# World j of a run uses seed + j * WORLD_SEED_STRIDE (episodes then add their index), as the
# in-process training sampler numbers its worlds' layouts.
from hnrn_core.training.transitions import WORLD_SEED_STRIDE  # noqa: E402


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
    ros2: bool = False
    """Also publish the fleet on ROS 2 topics (`hnrn serve ros2-bridge`, one world only)."""
    progress: bool = True
    log_dir: str | None = None
    learner_args: list[str] = field(default_factory=list)
    startup_timeout_s: float = 60.0
    duration_s: float | None = None
    """Stop the run after this long (training with episodes=0)."""
    extra_world_args: list[str] = field(default_factory=list)
    pin_agents: bool = True
    """Pin agent i to CPU i mod n (see `agent_cpus`)."""
    respawn: bool = False
    """Restart dead agents, learner, recorder and Foxglove bridge (`RestartPolicy`)."""
    restart_policy: RestartPolicy = field(default_factory=RestartPolicy)
    env: dict = field(default_factory=dict)
    """Extra environment of every child."""
    world_scenarios: list[str] | None = None
    """One scenario per world (w0, w1, ...) instead of `scenario` for all (a training mix)."""
    external_learner: bool = False
    """With `learn`: the learner is not a child: the calling process (`hnrn train ddpg
    --distributed`) or `hnrn serve learner` on another host; the worlds still wait for its
    liveliness token."""
    port: int | None = None
    """The router's loopback port (default a free one)."""
    listen: list[str] = field(default_factory=list)
    """More endpoints the router listens on (e.g. tcp/0.0.0.0:7447): where services on other
    hosts connect."""
    agent_args: list[str] = field(default_factory=list)
    """Extra arguments of every agent (e.g. its reward spec)."""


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
    deaths: list[dict] = field(default_factory=list)
    """Every process that died unexpectedly (`deploy.supervisor.Death.as_dict`), in order."""
    recordings: list[str] = field(default_factory=list)
    """The recorder's files: `record`, then one per restarted recorder."""


def resolve_scenario(scenario: str, agents: int | None) -> tuple[str, int]:
    from hnrn_core.scenarios import FAMILIES, parse_name

    if agents is not None and agents < 1:
        raise UserError(f"--agents must be >= 1, got {agents}")
    if scenario in FAMILIES:
        if agents is None:
            raise UserError(f"scenario family {scenario!r} needs --agents N (or pass {scenario}-N)")
        scenario = f"{scenario}-{agents}"
    if "," in scenario:  # a cycle of layouts (hnrn_core/scenarios/cycle.py): as many robots as its largest
        from hnrn_core.scenarios.cycle import cycle_robots, parse_cycle

        n = cycle_robots(parse_cycle(scenario))
    else:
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


def rss_mb(pid: int) -> float | None:
    try:
        return psutil.Process(pid).memory_info().rss / 2**20
    except psutil.Error:
        return None


class AgentRss:
    """The largest RSS seen over the agents, read `per_call` agents per call, in turn (32 agents,
    4 per 0.1 s pass of the supervision loop: each every 0.8 s). Why not all at once: reading
    32 processes' memory is ~1 ms of CPU, and once a second that landed inside the window in
    which the agents answer a realtime tick."""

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


def _world_argv(cfg: LaunchConfig, world: str, seed: int, endpoint: str, result: Path, scenario: str) -> list[str]:
    argv = ["world", "--world", world, "--scenario", scenario, "--seed", str(seed), "--mode", cfg.mode,
            "--episodes", str(cfg.episodes), "--backend", cfg.backend, "--connect", endpoint, "--result", str(result),
            "--startup-timeout", str(cfg.startup_timeout_s), "--start-without-missing"]
    if cfg.max_steps is not None:
        argv += ["--max-steps", str(cfg.max_steps)]
    if cfg.record:
        argv += ["--wait-for", "recorder"]
    if cfg.learn:  # the learner imports torch: the first experience must not find nobody listening
        argv += ["--wait-for", "learner"]
    if cfg.ros2:  # ROS 2 tools see the episode from step 0
        argv += ["--wait-for", "ros2-bridge"]
    return argv + list(cfg.extra_world_args)


def _learner_variant(learner_args: list[str]) -> str:
    """The learner service's variant (services/learner.py `resolve_variant`) from its arguments."""
    from hnrn_core.policies.numpy_actor import NumpyActor
    from hnrn_core.training.transitions import actor_variant

    if "--variant" in learner_args:
        return learner_args[learner_args.index("--variant") + 1]
    if "--init-actor" in learner_args:
        return actor_variant(NumpyActor.from_npz(learner_args[learner_args.index("--init-actor") + 1]).input_dim)
    return "memory"


def _check_ros2(cfg: LaunchConfig) -> None:
    import importlib.util

    if cfg.worlds != 1:
        raise UserError("--ros2 bridges one world (ROS 2 topics have no world segment): use --worlds 1")
    if importlib.util.find_spec("rclpy") is None:
        raise UserError("--ros2 needs ROS 2's rclpy: install the ros2 extra: pip install -e '.[ros2]'")


def launch(cfg: LaunchConfig, out=sys.stderr, stop=None) -> LaunchResult:
    """Run the whole system once; always leaves no process behind. `stop` (a threading.Event):
    once set, the worlds are stopped and the run ends as at `duration_s`."""
    from deploy.observer import FleetObserver
    from services.transport import free_port, wait_for_port

    cfg.scenario, _ = resolve_scenario(cfg.scenario, cfg.agents)
    # The children run in the repository: a relative path is the caller's.
    if cfg.record:
        cfg.record = str(Path(cfg.record).resolve())
    if cfg.log_dir:
        cfg.log_dir = str(Path(cfg.log_dir).resolve())
    if cfg.worlds < 1:
        raise UserError(f"--worlds must be >= 1, got {cfg.worlds}")
    _tcp_listen(cfg.listen)
    scenarios = list(cfg.world_scenarios or [cfg.scenario] * cfg.worlds)
    if len(scenarios) != cfg.worlds:
        raise UserError(f"{len(scenarios)} world scenarios for {cfg.worlds} worlds")
    counts = [resolve_scenario(sc, None)[1] for sc in scenarios]
    if cfg.mode not in ("lockstep", "realtime"):
        raise UserError(f"unknown mode {cfg.mode!r}: use lockstep or realtime")
    if cfg.ros2:
        _check_ros2(cfg)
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
    elif cfg.learn and policy == "hnrn" and "--init-actor" not in learner_args and not cfg.external_learner:
        from hnrn_core.policies.hnrn import WEIGHTS_DIR

        # The learner continues from the actor the agents start with (unless it has a checkpoint).
        learner_args += ["--init-actor", str(Path(policy_options.get("weights_dir") or WEIGHTS_DIR) / "actor.npz")]
    if warning:
        print(f"hnrn launch: {warning}", file=out)
    port = cfg.port or free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    worlds = [f"w{j}" for j in range(cfg.worlds)]
    if cfg.respawn and cfg.learn and "--checkpoint-dir" not in learner_args:
        # a restarted learner resumes (its weights, and versions newer than the agents run)
        learner_args += ["--checkpoint-dir", str(log_dir / "learner-checkpoint")]
    observer = None

    def on_event(kind: str, child, death: Death | None) -> None:
        if death is not None:
            print(f"hnrn launch: {death.line()}" + ("" if death.role in FATAL_ROLES or death.action != "none"
                                                   else "; the run goes on without it"), file=out, flush=True)
        if observer is None:
            return
        kind = {"died": "process_died", "restarted": "restarted"}[kind]
        if death is not None and death.action == "given_up":
            kind = "gave_up"
        detail = death.as_dict() if death is not None else {"role": child.role, "name": child.name, "pid": child.pid,
                                                           "start": child.starts}
        for w in ([child.name.split("-")[0]] if child.role == "agent" else worlds):
            try:
                observer.publish_event(w, kind, child.robot, detail)
            except Exception as exc:  # the report of a fault must not become one
                print(f"hnrn launch: could not publish the {kind} event: {exc}", file=out)

    sup = Supervisor(log_dir, respawn=RESPAWNED_ROLES if cfg.respawn else (), policy=cfg.restart_policy,
                     env=cfg.env, on_event=on_event, out=out)
    t0 = time.monotonic()
    previous = _sigterm_as_interrupt()
    rc = EXIT_FAILED
    results: list[dict] = []
    max_rss = None
    interrupted = False
    cpu_by_role: dict = {}
    recordings: list[str] = []
    try:
        sup.spawn("router", "router", ["router", "--listen", endpoint, *[a for e in cfg.listen for a in ("--listen", e)]])
        if not wait_for_port("127.0.0.1", port, 10.0):
            raise UserError(f"the zenoh router did not come up on {endpoint}: see {log_dir}/router.log")
        for host, extra in _tcp_listen(cfg.listen):
            if not wait_for_port("127.0.0.1" if host in ("0.0.0.0", "[::]") else host, extra, 10.0):
                raise UserError(f"the zenoh router could not listen on {host}:{extra} (an address of this host? a free "
                                f"port?): see {log_dir}/router.log")
        if cfg.learn and cfg.external_learner and cfg.listen:
            print(f"hnrn launch: the worlds wait for a learner: on another host run `hnrn serve learner --connect "
                  f"{cfg.listen[0].replace('0.0.0.0', 'THIS_HOST')} --worlds {','.join(worlds)}`", file=out, flush=True)
        expected = {(w, f"robot{i}") for j, w in enumerate(worlds) for i in range(counts[j])}
        observer = FleetObserver(endpoint, worlds, clock=cfg.progress, events=True, expected_live=expected)
        if cfg.record:
            Path(cfg.record).parent.mkdir(parents=True, exist_ok=True)
            sup.spawn("recorder", "recorder", recorder_argv(cfg.record, worlds, endpoint, sup, recordings))
        if cfg.foxglove:
            sup.spawn("foxglove", "foxglove", ["foxglove", "--port", str(cfg.foxglove_port), "--connect", endpoint])
            print(f"hnrn launch: Foxglove live view on ws://127.0.0.1:{cfg.foxglove_port} "
                  f"(layout deploy/foxglove/hnrn-layout.json)", file=out)
        if cfg.ros2:
            sup.spawn("ros2", "ros2-bridge", ["ros2-bridge", "--world", worlds[0], "--connect", endpoint,
                                              "--result", str(log_dir / "ros2-bridge-result.json")])
            print("hnrn launch: the fleet on ROS 2 (/robotN/scan, /robotN/odom, /clock, ...; docs/ros2.md)", file=out)
        if cfg.learn and not cfg.external_learner:
            sup.spawn("learner", "learner", ["learner", "--connect", endpoint, "--worlds", ",".join(worlds), "--result",
                                             str(log_dir / "learner-result.json"), *learner_args])
        # Agents first: the world's numba laser import would slow their start.
        agent_argv = ["--policy", policy, "--policy-options", json.dumps(policy_options), "--connect", endpoint]
        if cfg.learn:
            agent_argv.append("--learn")
        agent_argv += list(cfg.agent_args)
        if cfg.learn and "--reward" not in agent_argv:
            # the learner's variant's reward (hnrn_core.training.transitions.RewardSpec, the
            # trainer's defaults), as `hnrn train ddpg` would compute it
            from hnrn_core.training.transitions import RewardSpec

            agent_argv += ["--reward", json.dumps(RewardSpec(variant=_learner_variant(learner_args)).as_dict())]
        total = sum(counts)
        cpus = agent_cpus(total) if cfg.pin_agents else [None] * total
        for j, w in enumerate(worlds):
            for i in range(counts[j]):
                sup.spawn("agent", f"{w}-robot{i}", ["agent", "--world", w, "--robot", f"robot{i}", *agent_argv],
                          cpu=cpus[sum(counts[:j]) + i], robot=f"robot{i}")
        result_files = {}
        for j, w in enumerate(worlds):
            result_files[w] = log_dir / f"{w}-result.json"
            sup.spawn("world", w, _world_argv(cfg, w, cfg.seed + j * WORLD_SEED_STRIDE, endpoint, result_files[w],
                                              scenarios[j]))
        rc, max_rss = _supervise(cfg, sup, observer, worlds, t0, out, stop)
        for c in sup.children.values():
            used = sup.cpu_s(c.name)
            if used is not None:
                cpu_by_role[c.role] = cpu_by_role.get(c.role, 0.0) + used
        for w in worlds:
            if result_files[w].exists():
                results.append(json.loads(result_files[w].read_text()))
    except KeyboardInterrupt:
        interrupted = True
        rc = EXIT_INTERRUPTED
        print("hnrn launch: interrupted, stopping every process", file=out)
    finally:
        sup.shutdown()
        if observer is not None:
            observer.close()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    if interrupted:
        raise KeyboardInterrupt
    startup = (observer.seen.all_live_at - t0) if observer and observer.seen.all_live_at else None
    learner = None
    lr = log_dir / "learner-result.json"
    if lr.exists():
        learner = json.loads(lr.read_text())
    exp_rate = learner.get("experience_per_s") if learner else None
    if rc == EXIT_OK and sup.deaths:
        rc = EXIT_COMPLETED_WITH_FAILURES
    return LaunchResult(rc, results, startup, time.monotonic() - t0, max_rss, cfg.record, str(log_dir), learner, exp_rate,
                        sup.all_pids(), cpu_by_role, [d.as_dict() for d in sup.deaths], recordings)


def _tcp_listen(endpoints: list[str]) -> list[tuple[str, int]]:
    """(host, port) of each tcp/HOST:PORT endpoint; UserError naming a malformed one."""
    out = []
    for e in endpoints:
        proto, _, rest = e.partition("/")
        host, _, port = rest.rpartition(":")
        if proto != "tcp" or not host or not port.isdigit():
            raise UserError(f"--listen {e!r}: pass tcp/ADDRESS:PORT, e.g. tcp/0.0.0.0:7447")
        out.append((host, int(port)))
    return out


def restart_file(record: str, start: int) -> str:
    """The recording of the recorder's start number `start`: RUN.mcap, then RUN.1.mcap, RUN.2.mcap ..."""
    if start <= 1:
        return record
    p = Path(record)
    return str(p.with_name(f"{p.stem}.{start - 1}{p.suffix or '.mcap'}"))


RECORDER_LEAD_S = 1.5
"""A restarted recorder fetches from the caches what was published from this long before its
predecessor died (that one flushed every 0.5 s: a SIGKILL lost at most its last ~0.6 s)."""


def recorder_argv(record: str, worlds: list[str], endpoint: str, sup: Supervisor, files: list[str]):
    def argv(start: int) -> list[str]:
        out = restart_file(record, start)
        files.append(out)
        extra = []
        died = [d for d in sup.deaths if d.role == "recorder"]
        if start > 1 and died:
            extra = ["--since-ns", str(died[-1].wall_ns - int(RECORDER_LEAD_S * 1e9))]
        return ["recorder", "--output", out, "--world", ",".join(worlds), "--connect", endpoint, *extra]

    return argv


def _sigterm_as_interrupt():
    """SIGTERM to the launcher takes the same orderly path as Ctrl-C."""
    def handler(signum, frame):
        raise KeyboardInterrupt

    try:
        return signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread
        return None


def _supervise(cfg: LaunchConfig, sup: Supervisor, observer, worlds, t0, out, stop=None) -> tuple[int, float | None]:
    bar = None
    if cfg.progress:
        from tqdm import tqdm

        total = None if cfg.episodes != 1 else (cfg.max_steps or 600)
        bar = tqdm(total=total, desc=f"{cfg.scenario} {cfg.mode}", unit="step", file=out, leave=False)
    rss = AgentRss()
    shown = 0
    try:
        while True:
            for d in sup.poll():
                if d.role in FATAL_ROLES:
                    print(f"hnrn launch: the run cannot go on without its {d.role}: stopping every process; last "
                          f"lines of {sup.log_dir / (d.name + '.log')}:\n{sup.log_tail(d.name)}", file=out)
                    return EXIT_FAILED, rss.max_mb
            if all(not c.alive() for c in sup.of_role("world")):
                return EXIT_OK, rss.max_mb
            if (cfg.duration_s is not None and time.monotonic() - t0 > cfg.duration_s) or (stop is not None and stop.is_set()):
                sup.stop(("world",), 10.0)
                return EXIT_OK, rss.max_mb
            seen = observer.seen
            if seen.all_live_at is not None:
                rss.sample([c.pid for c in sup.of_role("agent") if c.alive()])
            if bar is not None:
                with observer.lock:
                    steps = sum(c.step for c in seen.last_clock.values()) // max(1, len(worlds))
                    live = len(seen.live & observer.expected_live)
                if steps > shown:
                    bar.update(steps - shown)
                    shown = steps
                bar.set_postfix_str(f"live {live}/{len(observer.expected_live)}", refresh=False)
            time.sleep(0.1)
    finally:
        if bar is not None:
            bar.close()
