"""`hnrn bench soak --agents 32 --minutes M --json`: a long realtime run with faults injected.

Router, a realtime world (episodes back to back), one agent process per robot and a recorder run
for M minutes; every `--fault-every` seconds one fault is injected, in turn: an agent SIGKILLed
and restarted a second later (survived when the world reports it `joined` again), or the
recorder SIGKILLed and a new one started on a new file (survived when the killed file is still
readable record by record and the new recorder is up). At the end everything is stopped
gracefully and the recordings are compared with what an observer saw published:

- `deadline_misses`: live robots whose command missed its 10 Hz tick (the world's count);
- `max_rss_mb` per role and `rss_mb_over_time` (one sample per `--rss-every` s), and
  `rss_growth_mb` (last sample minus the one after the first minute: memory growth);
- `messages_lost`: clock and per-robot state messages published (by the tick's time stamp) while a
  recorder was up (from its token appearing until the end, or until one second before it was killed: the loss a
  SIGKILL is allowed) that no recording holds; 0 is the goal;
- `faults_injected`, `faults_survived`, per kind; `collisions` during the run (robots that
  collided, all causes) and `collisions_of_fault_victims` (a killed agent's robot colliding
  between the kill and 3 s after its new agent joined: the collisions a fault may have caused).
"""

from __future__ import annotations

import json
import os
import random
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path

from hnrn_core.errors import UserError

READY_MARGIN_S = 0.1
"""A new recorder is held to everything published from this long after its token appeared."""
KILL_TAIL_S = 1.0
"""A SIGKILLed recorder may lose what it received in its last second (chunks flush every 1 s)."""


def add_arguments(p) -> None:
    p.add_argument("--agents", type=int, default=32, help="robots = agent processes (scenario random-N)")
    p.add_argument("--minutes", type=float, default=10.0, help="duration of the run")
    p.add_argument("--fault-every", type=float, default=5.0, help="seconds between two injected faults")
    p.add_argument("--recorder-every", type=int, default=4, help="every k-th fault drops the recorder, the others kill an agent")
    p.add_argument("--scenario", default="random", help="scenario family (robots = --agents)")
    p.add_argument("--policy", default="hnrn", help="agent method (the target controller stands in if HNRN weights are missing)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--rss-every", type=float, default=5.0, help="seconds between RSS samples")
    p.add_argument("--out-dir", default=None, help="logs and recordings (default a temporary directory)")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")


def _stream_ids(path: Path) -> tuple[set, int, bool]:
    """{(topic, publish_time)} of clock/state messages in an MCAP read record by record (works on
    a killed writer's file), the message count, and whether the tail was torn."""
    from mcap.reader import NonSeekingReader

    ids: set = set()
    count = 0
    torn = False
    try:
        f = open(path, "rb")
    except OSError:
        return ids, 0, True
    with f:
        it = NonSeekingReader(f).iter_messages(log_time_order=False)
        while True:
            try:
                _, channel, message = next(it)
            except StopIteration:
                break
            except Exception:  # torn tail of a SIGKILLed writer
                torn = True
                break
            count += 1
            topic = channel.topic
            if topic.endswith("/state") or topic.endswith("/clock"):
                ids.add((topic, message.publish_time))
    return ids, count, torn


class _Published:
    """Observer side: (topic, stamp) and receipt time of every clock/state message, plus events."""

    def __init__(self, endpoint: str, world: str):
        import queue

        from services import messages as msg
        from services.transport import ZenohConfig, open_session

        self.msg = msg
        self.q: queue.SimpleQueue = queue.SimpleQueue()
        self.seen: list[tuple[float, str, int]] = []
        self.clock_pub: dict[int, float] = {}
        """stamp_ns -> when the world published that tick, on this process's monotonic clock (the
        clock message carries the world's wall time; same host, so one offset converts it)."""
        self.wall_to_mono = time.monotonic() - time.time()
        self.events: list[tuple[float, object]] = []
        self.lock = threading.Lock()
        self.session = open_session(ZenohConfig(mode="client", connect=[endpoint]))
        put = lambda s: self.q.put((time.monotonic(), str(s.key_expr), s.payload.to_bytes()))  # noqa: E731
        self.subs = [self.session.declare_subscriber(k, put)
                     for k in (f"hnrn/{world}/*/state", msg.world_key(world, "clock"), msg.world_key(world, "events"))]
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._drain, daemon=True)
        self.thread.start()

    def _drain(self) -> None:
        import queue

        msg = self.msg
        while not self._stop.is_set() or not self.q.empty():
            try:
                t, key, data = self.q.get(timeout=0.1)
            except queue.Empty:
                continue
            try:
                if key.endswith("/events"):
                    e = msg.decode_event(data, key)
                    with self.lock:
                        self.events.append((t, e))
                elif key.endswith("/clock"):
                    c = msg.decode_clock(data, key)
                    with self.lock:
                        self.seen.append((t, key, c.stamp_ns))
                        self.clock_pub[c.stamp_ns] = c.wall_ns / 1e9 + self.wall_to_mono
                else:
                    s = msg.decode_state(data, key)
                    with self.lock:
                        self.seen.append((t, key, s.stamp_ns))
            except msg.DecodeError:
                continue

    def recorder_live(self, world: str) -> bool:
        replies = self.session.liveliness().get(self.msg.alive_key(world, "recorder"), timeout=1.0)
        return any(r.ok is not None for r in replies)

    def close(self) -> None:
        for s in self.subs:
            s.undeclare()
        self.session.close()
        self._stop.set()
        self.thread.join(10.0)


def soak(agents: int, minutes: float, fault_every_s: float = 5.0, recorder_every: int = 4, scenario: str = "random",
         policy: str = "hnrn", seed: int = 0, rss_every_s: float = 5.0, out_dir: str | None = None,
         progress: bool = True) -> dict:
    from deploy.launch import resolve_scenario
    from tools.faults import Cluster

    if agents < 1:
        raise UserError(f"--agents must be >= 1, got {agents}")
    if minutes <= 0 or fault_every_s <= 0 or rss_every_s <= 0:
        raise UserError("--minutes, --fault-every and --rss-every must be positive")
    if recorder_every < 1:
        raise UserError(f"--recorder-every must be >= 1, got {recorder_every}")
    scenario, n = resolve_scenario(scenario, agents)
    if policy == "hnrn":
        from hnrn_core.policies.hnrn import WEIGHTS_DIR

        missing = [f for f in ("actor.npz", "hmm.npz") if not (WEIGHTS_DIR / f).exists()]
        if missing:
            print(f"hnrn bench soak: HNRN weights {', '.join(missing)} missing in {WEIGHTS_DIR}: "
                  f"agents run the target controller", file=sys.stderr)
            policy = "target"
    out = Path(out_dir or tempfile.mkdtemp(prefix="hnrn-soak-"))
    out.mkdir(parents=True, exist_ok=True)
    rng = random.Random(seed)
    world = "w0"
    robots = [f"robot{i}" for i in range(n)]
    faults = {"agent_kill": [0, 0], "recorder_drop": [0, 0]}  # kind -> [injected, survived]
    recorders: list[dict] = []  # {"file", "ready", "end", "killed"}
    rss_samples: list[dict] = []
    max_rss: dict[str, float] = {}
    pending_joins: list[tuple[str, float]] = []
    kills: list[tuple[str, float]] = []
    duration = minutes * 60.0
    load_start = os.getloadavg()[0]

    def sample_rss(cluster, t0):
        groups: dict[str, list[float]] = {}
        for name, mb in cluster.rss().items():
            role = cluster.children[name].role
            groups.setdefault(role, []).append(mb)
            max_rss[role] = max(max_rss.get(role, 0.0), mb)
        row = {"t_s": round(time.monotonic() - t0, 1)}
        for role, vals in groups.items():
            row[role] = round(max(vals), 1)
            if role == "agent":
                row["agent_mean"] = round(sum(vals) / len(vals), 1)
        rss_samples.append(row)

    def start_recorder(cluster, obs, k):
        f = out / f"rec-{k}.mcap"
        cluster.start("recorder", "recorder", ["--output", str(f), "--world", world])
        rec = {"file": f, "ready": None, "end": None, "killed": False}
        recorders.append(rec)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if obs.recorder_live(world):
                # Its subscriber was declared before its token: whatever is published from now on
                # is routed to it (a small margin for the token's own trip).
                rec["ready"] = time.monotonic() + READY_MARGIN_S
                return rec
            time.sleep(0.1)
        return rec

    with Cluster(out / "logs") as cluster:
        obs = _Published(cluster.endpoint, world)
        try:
            start_recorder(cluster, obs, 0)
            for r in robots:
                cluster.start(r, "agent", ["--robot", r, "--policy", policy])
            cluster.start("world", "world", ["--scenario", scenario, "--seed", str(seed), "--mode", "realtime",
                                             "--episodes", "0", "--startup-timeout", "180", "--wait-for", "recorder",
                                             "--result", str(out / "world.json")])
            deadline = time.monotonic() + 240
            while not obs.seen or not any(k.endswith("/clock") for _, k, _ in obs.seen[-50:]):
                if time.monotonic() > deadline or not cluster.alive("world"):
                    raise UserError(f"the soak run did not start: {cluster.log('world', 5)}")
                time.sleep(0.2)
            t0 = time.monotonic()
            next_fault = t0 + fault_every_s
            next_rss = t0
            k_fault = 0
            bar = None
            if progress:
                from tqdm import tqdm

                bar = tqdm(total=int(duration), desc=f"soak {scenario} realtime", unit="s", file=sys.stderr, leave=False)
            while time.monotonic() - t0 < duration:
                now = time.monotonic()
                if not cluster.alive("world"):
                    raise UserError(f"the world died during the soak run: {cluster.log('world', 5)}")
                if now >= next_rss:
                    sample_rss(cluster, t0)
                    next_rss += rss_every_s
                if now >= next_fault:
                    k_fault += 1
                    if k_fault % recorder_every == 0:
                        faults["recorder_drop"][0] += 1
                        recorders[-1]["end"] = time.monotonic() - KILL_TAIL_S
                        recorders[-1]["killed"] = True
                        cluster.kill("recorder", signal.SIGKILL)
                        start_recorder(cluster, obs, len(recorders))
                    else:
                        # not one whose new agent is still starting (that would be two faults at once)
                        joined_now = {(e.robot, t) for t, e in list(obs.events) if e.kind == "joined"}
                        starting = {v for v, tr in pending_joins if not any(r == v and t >= tr - 0.5 for r, t in joined_now)}
                        victim = rng.choice([r for r in robots if r not in starting] or robots)
                        faults["agent_kill"][0] += 1
                        kills.append((victim, time.monotonic()))
                        cluster.kill(victim, signal.SIGKILL)
                        time.sleep(1.0)
                        cluster.restart(victim)
                        pending_joins.append((victim, time.monotonic()))
                    next_fault = time.monotonic() + fault_every_s
                if bar is not None:
                    bar.n = min(int(duration), int(time.monotonic() - t0))
                    bar.refresh()
                time.sleep(0.05)
            if bar is not None:
                bar.close()
            deadline = time.monotonic() + 60.0  # let the last restarted agents join
            while time.monotonic() < deadline:
                joined_now = {(e.robot, t) for t, e in list(obs.events) if e.kind == "joined"}
                if all(any(r == v and t >= tr - 0.5 for r, t in joined_now) for v, tr in pending_joins):
                    break
                time.sleep(0.2)
            sample_rss(cluster, t0)
            cluster.stop("world", timeout_s=30)
            world_stopped = time.monotonic()
            time.sleep(0.5)
            for r in robots:
                cluster.stop(r)
            recorders[-1]["end"] = world_stopped
            cluster.stop("recorder", timeout_s=60)
        finally:
            obs.close()
    world_result = json.loads((out / "world.json").read_text()) if (out / "world.json").exists() else {}

    joined = [(t, e.robot) for t, e in obs.events if e.kind == "joined"]
    collided = [(t, e.robot) for t, e in obs.events if e.kind == "collided"]
    # A killed agent's robot stands still until its new agent joins: a collision of that robot
    # from the kill to 3 s after the rejoin is one the fault may have caused.
    victim_collisions = 0
    for victim, t_kill in kills:
        t_join = min((t for t, r in joined if r == victim and t >= t_kill), default=float("inf"))
        victim_collisions += sum(1 for t, r in collided if r == victim and t_kill <= t <= t_join + 3.0)
    not_rejoined = []
    for victim, t_restart in pending_joins:
        if any(r == victim and t >= t_restart - 0.5 for t, r in joined):
            faults["agent_kill"][1] += 1
        else:
            not_rejoined.append({"robot": victim, "restarted_at_s": round(t_restart - t0, 1)})
    published = 0
    lost = 0
    recorded_total = 0
    per_recorder = []
    for i, rec in enumerate(recorders):
        ids, count, torn = _stream_ids(rec["file"])
        recorded_total += count
        # survived: what the killed one wrote is readable, and its successor came up (token seen)
        if rec["killed"] and count > 0 and i + 1 < len(recorders) and recorders[i + 1]["ready"] is not None:
            faults["recorder_drop"][1] += 1
        if rec["ready"] is None or rec["end"] is None:
            continue
        # by publication time (the tick's clock), not by when this busy observer got round to it
        expected = {(k, s): t for t, k, s in ((obs.clock_pub.get(s, t), k, s) for t, k, s in obs.seen)
                    if rec["ready"] <= t <= rec["end"]}
        missing = sorted(round(t - t0, 2) for ks, t in expected.items() if ks not in ids)
        published += len(expected)
        lost += len(missing)
        per_recorder.append({"file": rec["file"].name, "from_s": round(rec["ready"] - t0, 1), "to_s": round(rec["end"] - t0, 1),
                             "killed": rec["killed"], "expected": len(expected), "lost": len(missing),
                             "lost_at_s": missing[:20]})
    episodes = world_result.get("episodes", [])
    collisions = sum(int(round(e["metrics"].get("collision_rate", 0) * n)) for e in episodes if "metrics" in e)
    growth = {}
    if len(rss_samples) >= 3:
        base = next((s for s in rss_samples if s["t_s"] >= 60.0), rss_samples[1])
        growth = {k: round(rss_samples[-1][k] - base[k], 1) for k in rss_samples[-1] if k != "t_s" and k in base}
    return {
        "agents": n, "minutes": minutes, "mode": "realtime", "scenario": scenario, "policy": policy,
        "steps": sum(e.get("steps", 0) for e in episodes), "episodes": len(episodes),
        "deadline_misses": world_result.get("deadline_misses"),
        "deadline_miss_rate": (world_result["deadline_misses"] / max(1, n * sum(e.get("steps", 0) for e in episodes))
                               if "deadline_misses" in world_result else None),
        "max_rss_mb": {k: round(v, 1) for k, v in max_rss.items()},
        "rss_growth_mb": growth,
        "rss_mb_over_time": rss_samples,
        "messages_published": published, "messages_recorded": recorded_total, "messages_lost": lost,
        "recordings": per_recorder, "not_rejoined": not_rejoined,
        "faults_injected": sum(v[0] for v in faults.values()),
        "faults_survived": sum(v[1] for v in faults.values()),
        "faults": {k: {"injected": v[0], "survived": v[1]} for k, v in faults.items()},
        "collisions": collisions, "collisions_of_fault_victims": victim_collisions,
        "rejected": world_result.get("rejected"),
        "latency_ms_p50": world_result.get("latency_ms_p50"), "latency_ms_p99": world_result.get("latency_ms_p99"),
        "loadavg_1min": [round(load_start, 1), round(os.getloadavg()[0], 1)],
        "out_dir": str(out),
    }


def run(args) -> int:
    res = soak(args.agents, args.minutes, args.fault_every, args.recorder_every, args.scenario, args.policy, args.seed,
               args.rss_every, args.out_dir, progress=not args.json)
    if args.json:
        print(json.dumps(res))
    else:
        over = res.pop("rss_mb_over_time")
        for k, v in res.items():
            print(f"{k}: {v}")
        print(f"rss samples: {len(over)} (see --json)")
    return 0 if res["faults_survived"] == res["faults_injected"] and res["messages_lost"] == 0 else 1
