"""The learner on another host, on one machine: `hnrn serve learner` in its own network
namespace, the router, world and agents (`hnrn launch --learn --no-local-learner`) in the root
one; then the same run with the learner beside them, and the ratio of the two.

    sudo .venv/bin/hnrn bench learner-netns --duration 75 --json
    sudo .venv/bin/python -m deploy.netns_learner --duration 75 --json     # the same

Topology: a namespace `hnrn-learner-<pid>` holds one end of a veth pair (10.200.0.2/24), the
root namespace the other (10.200.0.1/24). The router listens on loopback for the world and the
agents and on tcp/10.200.0.1:<port> for the learner, which connects to that endpoint only:
every transition in and every actor out crosses the veth over TCP, multicast and gossip
scouting off everywhere. On two machines it is the same two commands (docs/design.md, "The
learner on another host").

Figures of each run: the learner's experience/s (over the time rows came) and updates/s (over
the time it updated), the versions it published, and from a watcher in the root namespace the
actors that reached the fleet's side and the versions each agent's commands report (a swap is an
agent answering with a version newer than the one it started with), with the lag from an
actor's arrival to the first command computed with it. The namespace and the veth are deleted
at the end, also on an error, Ctrl-C or SIGTERM; only those created here (a SIGKILLed run
leaves them behind: `ip netns del hnrn-learner-<pid>` deletes both).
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
from pathlib import Path

import numpy as np

from deploy.supervisor import REPO, child_env, stop_process_group
from hnrn_core.errors import UserError

SUBNET = "10.200.0"
NOT_PERMITTED = ("run it as root (sudo .venv/bin/hnrn bench learner-netns), or run the learner on another "
                 "host as docs/design.md says")


def _ip(*argv: str) -> None:
    proc = subprocess.run(["ip", *argv], capture_output=True, text=True)
    if proc.returncode != 0:
        raise UserError(f"`ip {' '.join(argv)}` failed ({proc.stderr.strip() or 'no reason given'}): {NOT_PERMITTED}")


class LearnerNetns:
    """A namespace with one veth end (`inner`) whose peer (`outer`) is in the root namespace;
    deletes both on exit, and nothing it did not create."""

    def __init__(self, subnet: str = SUBNET, tag: str | None = None):
        tag = tag or str(os.getpid() % 100000)
        self.name, self.outer, self.inner = f"hnrn-learner-{tag}", f"hnrnl{tag}r", f"hnrnl{tag}n"
        self.outer_addr, self.inner_addr = f"{subnet}.1", f"{subnet}.2"
        self._ns = self._link = False

    def __enter__(self) -> "LearnerNetns":
        from deploy.security.netns_harness import netns_unavailable

        why = netns_unavailable()
        if why:
            raise UserError(f"network namespaces unavailable: {why} (sudo .venv/bin/hnrn bench learner-netns); "
                            "without them, run the learner on another host as docs/design.md says")
        taken = subprocess.run(["ip", "-o", "-4", "addr", "show"], capture_output=True, text=True).stdout
        for line in taken.splitlines():
            if f" {self.outer_addr.rpartition('.')[0]}." in line:
                dev = line.split()[1]
                raise UserError(f"{self.outer_addr.rpartition('.')[0]}.0/24 is already on interface {dev} (a run "
                                f"killed earlier?): delete it (`ip link del {dev}`) or pass --subnet")
        try:
            _ip("netns", "add", self.name)
            self._ns = True
            _ip("link", "add", self.outer, "type", "veth", "peer", "name", self.inner, "netns", self.name)
            self._link = True
            _ip("addr", "add", f"{self.outer_addr}/24", "dev", self.outer)
            _ip("link", "set", self.outer, "up")
            _ip("-n", self.name, "addr", "add", f"{self.inner_addr}/24", "dev", self.inner)
            _ip("-n", self.name, "link", "set", self.inner, "up")
            _ip("-n", self.name, "link", "set", "lo", "up")
        except BaseException:
            self.close()
            raise
        return self

    def prefix(self) -> list[str]:
        return ["ip", "netns", "exec", self.name]

    def close(self) -> None:
        if self._link:  # deleting one end deletes the pair
            subprocess.run(["ip", "link", "del", self.outer], capture_output=True)
            self._link = False
        if self._ns:
            for _ in range(40):  # busy for a moment while its last process exits
                if subprocess.run(["ip", "netns", "del", self.name], capture_output=True).returncode == 0:
                    break
                time.sleep(0.05)
            self._ns = False

    def __exit__(self, *exc) -> None:
        self.close()


class FleetWatch:
    """A session on the fleet's side: actors that arrive there, the version every command names."""

    def __init__(self, endpoint: str):
        from services.transport import ZenohConfig, open_session

        self.lock = threading.Lock()
        self.first_version: dict[str, int] = {}
        self.versions: dict[str, set] = {}
        self.actor_seen: dict[int, float] = {}
        self.first_cmd: dict[int, float] = {}
        self.errors = 0
        self.swapped = threading.Event()
        self._cm = open_session(ZenohConfig(connect=[endpoint]))
        self.session = self._cm.__enter__()
        self.subs = [self.session.declare_subscriber("hnrn/*/*/cmd_vel", self._on_cmd),
                     self.session.declare_subscriber("hnrn/*/learner/actor", self._on_actor)]

    def _on_cmd(self, sample) -> None:
        from services import messages as msg

        key = str(sample.key_expr)
        try:
            v = int(msg.decode_cmd_vel(sample.payload.to_bytes(), key).weight_version)
        except Exception:  # counted: exceptions in callbacks are swallowed
            self.errors += 1
            return
        who = key.rsplit("/", 1)[0]
        with self.lock:
            first = self.first_version.setdefault(who, v)
            self.versions.setdefault(who, set()).add(v)
            self.first_cmd.setdefault(v, time.monotonic())
        if v > first:
            self.swapped.set()

    def _on_actor(self, sample) -> None:
        from services import messages as msg

        try:
            v = int(msg.decode_actor(sample.payload.to_bytes(), str(sample.key_expr)).version)
        except Exception:
            self.errors += 1
            return
        with self.lock:
            self.actor_seen.setdefault(v, time.monotonic())

    def figures(self) -> dict:
        with self.lock:
            news = {who: sorted(v for v in vs if v > self.first_version[who]) for who, vs in self.versions.items()}
            lags = [self.first_cmd[v] - t for v, t in self.actor_seen.items() if v in self.first_cmd]
        return {"agents": len(news), "agents_swapped": sum(1 for v in news.values() if v),
                "swaps": sum(len(v) for v in news.values()),
                "latest_version_run": max((v[-1] for v in news.values() if v), default=None),
                "actors_reached_fleet_side": len(self.actor_seen),
                "swap_lag_ms_median": float(np.median(lags) * 1e3) if lags else None, "watch_errors": self.errors}

    def close(self) -> None:
        for s in self.subs:
            s.undeclare()
        self._cm.__exit__(None, None, None)


def shipped_or_initial_actor(log_dir: Path) -> Path:
    """The actor the agents start with: the shipped one, else the launcher's initial actor."""
    from hnrn_core.policies.hnrn import WEIGHTS_DIR

    shipped = WEIGHTS_DIR / "actor.npz"
    return shipped if (shipped.exists() and (WEIGHTS_DIR / "hmm.npz").exists()) else log_dir / "fleet" / "init" / "actor.npz"


def run_once(where: str, duration_s: float, scenario: str = "random-4", seed: int = 0, ns: LearnerNetns | None = None,
             log_dir: Path | None = None, learning_starts: int = 1000, publish_every_s: float = 1.0,
             stop_when_swapped: bool = False, out=sys.stderr) -> dict:
    """One run of `duration_s` (launch to stop) with the learner in `ns` (`where` "netns") or in
    the root namespace ("root"); `stop_when_swapped`: end as soon as an agent runs a learner's
    actor. Every process started here has ended when it returns."""
    from services.transport import free_port, wait_for_port

    log_dir = Path(log_dir or tempfile.mkdtemp(prefix=f"hnrn-learner-{where}-"))
    log_dir.mkdir(parents=True, exist_ok=True)
    port = free_port()
    listen = []
    if where == "netns":
        listen = [f"tcp/{ns.outer_addr}:{free_port(ns.outer_addr)}"]
    learner_endpoint = listen[0] if listen else f"tcp/127.0.0.1:{port}"
    py = sys.executable
    fleet_argv = [py, "-m", "tools.cli", "launch", "--learn", "--no-local-learner", "--scenario", scenario, "--seed",
                  str(seed), "--episodes", "0", "--duration", str(duration_s), "--max-steps", "150", "--port", str(port),
                  "--log-dir", str(log_dir / "fleet"), "--no-progress", "--json",
                  *[a for e in listen for a in ("--listen", e)]]
    result_file = log_dir / "learner-result.json"
    procs: dict[str, subprocess.Popen] = {}
    logs = []
    watch = None
    t0 = time.monotonic()

    def start(name: str, argv: list[str]) -> subprocess.Popen:
        """`name`.log gets the process's stderr (and its stdout, but the fleet's JSON: `name`.json)."""
        err = stdout = open(log_dir / f"{name}.log", "wb")
        logs.append(err)
        if name == "fleet":
            stdout = open(log_dir / f"{name}.json", "wb")
            logs.append(stdout)
        procs[name] = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=stdout, stderr=err, env=child_env(),
                                       start_new_session=True, cwd=str(REPO))
        return procs[name]

    def tail(name: str) -> str:
        path = log_dir / f"{name}.log"
        return path.read_text(errors="replace")[-1500:] if path.exists() else ""

    try:
        fleet = start("fleet", fleet_argv)
        if not wait_for_port("127.0.0.1", port, 60.0):
            raise UserError(f"the fleet's router did not come up: see {log_dir}/fleet.log\n{tail('fleet')}")
        watch = FleetWatch(f"tcp/127.0.0.1:{port}")
        learner = start("learner", [*(ns.prefix() if where == "netns" else []), py, "-m", "services.main", "learner",
                                    "--connect", learner_endpoint, "--worlds", "w0", "--init-actor", str(shipped_or_initial_actor(log_dir)),
                                    "--learning-starts", str(learning_starts), "--publish-every", str(publish_every_s),
                                    "--result", str(result_file)])
        print(f"learner-netns: {where}: fleet on tcp/127.0.0.1:{port}, learner connects to {learner_endpoint}"
              + (f" from namespace {ns.name}" if where == "netns" else ""), file=out, flush=True)
        deadline = t0 + duration_s + 120.0
        while fleet.poll() is None:
            if learner.poll() is not None:
                raise UserError(f"the learner ({where}) exited with code {learner.returncode}: see {log_dir}/learner.log\n"
                                f"{tail('learner')}")
            if time.monotonic() > deadline:
                raise UserError(f"the fleet did not stop after {duration_s:g} s: see {log_dir}")
            if stop_when_swapped and watch.swapped.is_set():
                stop_process_group(fleet, 15.0)
                break
            time.sleep(0.1)
        stop_process_group(learner, 15.0)
        if stop_when_swapped and not watch.swapped.is_set():
            raise UserError(f"the fleet ended (code {fleet.returncode}) before an agent ran a learner's actor: see "
                            f"{log_dir}/fleet.log and learner.log\n{tail('fleet')}")
        if not stop_when_swapped and fleet.returncode != 0:
            raise UserError(f"the fleet exited with code {fleet.returncode}: see {log_dir}/fleet.log\n{tail('fleet')}")
        seen = watch.figures()
    finally:
        for p in procs.values():
            stop_process_group(p, 10.0)
        if watch is not None:
            watch.close()
        for log in logs:
            log.close()
    if not result_file.exists():
        raise UserError(f"the learner ({where}) wrote no result: see {log_dir}/learner.log\n{tail('learner')}")
    learned = json.loads(result_file.read_text())
    fleet_out = {}
    lines = (log_dir / "fleet.json").read_text().strip().splitlines()
    if lines and lines[-1].startswith("{"):
        fleet_out = json.loads(lines[-1])
    episodes = [e for w in fleet_out.get("worlds", []) for e in w.get("episodes", [])]
    return {"learner_in": where, "learner_endpoint": learner_endpoint, "scenario": scenario,
            "experience_per_s": learned.get("experience_per_s"), "updates_per_s": learned.get("updates_per_s"),
            "rows": learned.get("rows_this_run"), "updates": learned.get("updates"),
            "weights_published": learned.get("published_this_run"), "rejected": learned.get("rejected"),
            **seen, "episodes": len(episodes),
            "fleet_collision_rate": float(np.mean([e["metrics"]["collision_rate"] for e in episodes])) if episodes else None,
            "fleet_process_deaths": len(fleet_out.get("deaths", [])), "wall_s": round(time.monotonic() - t0, 1),
            "logs": str(log_dir)}


def _load() -> float | None:
    try:
        return float(Path("/proc/loadavg").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return None


def compare(duration_s: float, scenario: str = "random-4", seed: int = 0, subnet: str = SUBNET, out=sys.stderr) -> dict:
    """The run with the learner in its own namespace, then with it in the root one; the ratios."""
    log_dir = Path(tempfile.mkdtemp(prefix="hnrn-learner-netns-"))
    runs = {}
    with LearnerNetns(subnet) as ns:
        load = _load()
        runs["netns"] = {**run_once("netns", duration_s, scenario, seed, ns, log_dir / "netns", out=out),
                         "load_average_1min_at_start": load}
    load = _load()
    runs["root"] = {**run_once("root", duration_s, scenario, seed, None, log_dir / "root", out=out),
                    "load_average_1min_at_start": load}

    def ratio(name):
        a, b = runs["netns"].get(name), runs["root"].get(name)
        return a / b if a is not None and b else None

    return {"netns": runs["netns"], "root": runs["root"],
            "ratio_netns_over_root": {k: ratio(k) for k in ("experience_per_s", "updates_per_s", "weights_published",
                                                            "swaps")},
            "duration_s": duration_s, "cpus": os.cpu_count()}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--duration", type=float, default=75.0, help="seconds per run, launch to stop (two runs)")
    p.add_argument("--scenario", default="random-4")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--subnet", default=SUBNET, help="the veth's /24 (root side .1, the learner's side .2)")
    p.add_argument("--json", action="store_true")


def run(args) -> int:
    if not args.duration > 10:
        raise UserError(f"--duration must be > 10 s (the fleet's start-up is part of it), got {args.duration}")

    def as_interrupt(signum, frame):  # SIGTERM / SIGHUP take Ctrl-C's path: the namespace is deleted
        raise KeyboardInterrupt

    for sig in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, as_interrupt)
    res = compare(args.duration, args.scenario, args.seed, args.subnet)
    if args.json:
        print(json.dumps(res))
    else:
        for where in ("netns", "root"):
            r = res[where]
            print(f"learner in {where}: {r['experience_per_s']:.0f} transitions/s, {r['updates_per_s'] or 0:.1f} updates/s, "
                  f"{r['weights_published']} published, {r['swaps']} swaps by {r['agents_swapped']}/{r['agents']} agents")
        print(f"netns / root: {res['ratio_netns_over_root']}")
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m deploy.netns_learner", description=__doc__.splitlines()[0])
    add_arguments(p)
    try:
        return run(p.parse_args(argv))
    except UserError as exc:
        print(f"learner-netns: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("learner-netns: interrupted (namespace and veth deleted)", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
