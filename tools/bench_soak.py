"""`hnrn bench soak --agents 32 --minutes M --json`: a long realtime run with faults injected.

Router, a realtime world (episodes back to back), one agent process per robot (pinned as `hnrn
launch` pins them) and a recorder run for M minutes under the launcher's supervisor, which
restarts dead agents and recorders as `hnrn launch --respawn` does. Every `--fault-every`
seconds one fault is injected, in turn: an agent SIGKILLed (survived when the world reports it
`joined` again after its restart), or the recorder SIGKILLed (its successor writes a new file,
reaching back into the publishers' caches to its predecessor's death; survived when the killed
file is still readable record by record and the new recorder is up). At the end everything is
stopped gracefully and the recordings are compared with what the fleet observer saw published:

- `deadline_misses`: live robots whose command missed its 10 Hz tick (the world's count);
- `max_rss_mb` per role and `rss_mb_over_time` (one sample per `--rss-every` s), and
  `rss_growth_mb` (last sample minus the one after the first minute: memory growth);
- `messages_published` / `messages_lost`: every message the world published (derived from its
  clock ticks: state, scan, pose, goal, scene, clock for each tick), and the events and commands
  the observer received, against the union of the recordings; `messages_lost` =
  `messages_lost_graceful` (published while a recorder was up: the goal is 0) +
  `messages_lost_during_faults` (published from 1 s before a recorder's SIGKILL until its
  successor's token, or on a killed agent's keys until it rejoined); `messages_by_topic` splits it;
- `faults_injected`, `faults_survived`, per kind; `collisions` during the run (robots that
  collided, all causes) and `collisions_of_fault_victims` (a killed agent's robot colliding
  between the kill and 3 s after its new agent joined: the collisions a fault may have caused).
"""

from __future__ import annotations

import json
import os
import random
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

from hnrn_core.errors import UserError

KILL_TAIL_S = 1.0
"""A SIGKILLed recorder may lose what it received in its last second (chunks flush every 0.5 s):
a recorder fault's window opens this long before the kill and closes when the successor's
liveliness token is seen (its subscriber is declared before the token; what was published in
between is still in the publishers' caches and fetched by its history query, which reaches back
to the predecessor's death: `deploy.launch.RECORDER_LEAD_S`)."""
AGENT_TAIL_S = 0.5
"""An agent fault's window (for that robot's own keys): from this long before the kill to the rejoin."""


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


def _recorded(path: Path) -> tuple[Counter, dict, int, bool]:
    """What one MCAP holds, read record by record (works on a killed writer's file): a Counter of
    (topic, publish_time) ids, the clock ticks it saw {stamp: (step, final, wall_ns)}, the
    message count, and whether the tail was torn."""
    from mcap.reader import NonSeekingReader

    from services import messages as msg

    ids: Counter = Counter()
    ticks: dict = {}
    count = 0
    torn = False
    try:
        f = open(path, "rb")
    except OSError:
        return ids, ticks, 0, True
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
            ids[(channel.topic, message.publish_time)] += 1
            if channel.topic.endswith("/clock"):
                try:
                    c = msg.decode_clock(message.data, channel.topic)
                except msg.DecodeError:
                    continue
                ticks[c.stamp_ns] = (c.step, c.done, c.wall_ns)
    return ids, ticks, count, torn


def ledger(obs, recordings: list[tuple[Counter, dict]], robots: list[str], world: str,
           fault_windows: list[tuple[float, float]], agent_windows: dict[str, list[tuple[float, float]]],
           t0: float) -> dict:
    """Published vs recorded, per topic, split by whether the message left while a fault had the
    recorder down or starting (`fault_windows`, monotonic s; for an agent's own keys also its
    `agent_windows`) or on a graceful path (everything else). A message counts as recorded when
    any recording holds it (a restarted recorder fetches its predecessor's last second from the
    publishers' caches); one recorded twice counts once."""
    from services.world import WorldServiceConfig, tick_topics

    cfg = WorldServiceConfig()
    ticks = dict(obs.seen.ticks)
    for _, rec_ticks in recordings:
        for stamp, v in rec_ticks.items():
            ticks.setdefault(stamp, v)
    expected: Counter = Counter()
    when: dict = {}
    for stamp, (step, final, wall_ns) in ticks.items():
        t = wall_ns / 1e9 + obs.wall_to_mono
        robot_topics, world_topics = tick_topics(cfg, step, final)
        for topic in world_topics:
            expected[(f"hnrn/{world}/{topic}", stamp)] += 1
            when[(f"hnrn/{world}/{topic}", stamp)] = t
        for r in robots:
            for topic in robot_topics:
                expected[(f"hnrn/{world}/{r}/{topic}", stamp)] += 1
                when[(f"hnrn/{world}/{r}/{topic}", stamp)] = t
    for ident, n in obs.seen.counted.items():  # events and cmd_vel: as many as the observer received
        expected[ident] = max(expected[ident], n)
        when.setdefault(ident, obs.seen.sent_at.get(ident, t0))
    recorded: Counter = Counter()
    for ids, _ in recordings:
        recorded |= ids  # max per id

    def in_fault(ident, t) -> bool:
        if any(a <= t <= b for a, b in fault_windows):
            return True
        robot = ident[0].split("/")[2]
        return any(a <= t <= b for a, b in agent_windows.get(robot, ()))

    by_topic: dict = {}
    lost_graceful, lost_faults = [], []
    for ident, n in expected.items():
        topic = ident[0].rsplit("/", 1)[1]
        row = by_topic.setdefault(topic, {"published": 0, "recorded": 0, "lost_graceful": 0, "lost_during_faults": 0})
        got = min(n, recorded.get(ident, 0))
        row["published"] += n
        row["recorded"] += got
        if got < n:
            t = when[ident]
            fault = in_fault(ident, t)
            row["lost_during_faults" if fault else "lost_graceful"] += n - got
            (lost_faults if fault else lost_graceful).append((round(t - t0, 2), ident[0]))
    return {
        "messages_published": sum(expected.values()),
        "messages_lost_graceful": sum(r["lost_graceful"] for r in by_topic.values()),
        "messages_lost_during_faults": sum(r["lost_during_faults"] for r in by_topic.values()),
        "messages_by_topic": by_topic,
        "lost_graceful_at_s": sorted(lost_graceful)[:20],
        "lost_during_faults_at_s": sorted(lost_faults)[:20],
    }


def _collision_kinds(events) -> dict:
    """Collisions by what was hit: wall, obstacle, a moving robot, a stopped one (lost/arrived/collided)."""
    kinds: Counter = Counter()
    for e in events:
        for h in e.detail.get("hit", ["unknown"]):
            if isinstance(h, dict):
                moving = h.get("status") == "active" or any(abs(c) > 1e-9 for c in h.get("cmd", []))
                kinds["robot_" + ("moving" if moving else h.get("status", "stopped"))] += 1
            else:
                kinds[h] += 1
    return dict(kinds)


def soak(agents: int, minutes: float, fault_every_s: float = 5.0, recorder_every: int = 4, scenario: str = "random",
         policy: str = "hnrn", seed: int = 0, rss_every_s: float = 5.0, out_dir: str | None = None,
         progress: bool = True) -> dict:
    from deploy.launch import agent_cpus, recorder_argv, resolve_policy, resolve_scenario
    from deploy.observer import FleetObserver
    from deploy.supervisor import Supervisor
    from services import world as _world  # noqa: F401  imported now: the ledger needs it at the end
    from services.transport import free_port, wait_for_port

    if agents < 1:
        raise UserError(f"--agents must be >= 1, got {agents}")
    if minutes <= 0 or fault_every_s <= 0 or rss_every_s <= 0:
        raise UserError("--minutes, --fault-every and --rss-every must be positive")
    if recorder_every < 1:
        raise UserError(f"--recorder-every must be >= 1, got {recorder_every}")
    scenario, n = resolve_scenario(scenario, agents)
    policy, options, warning = resolve_policy(policy, {})
    if warning:
        print(f"hnrn bench soak: {warning}", file=sys.stderr)
    # absolute: the services run in the repository, a relative path would land there
    out = Path(out_dir or tempfile.mkdtemp(prefix="hnrn-soak-")).resolve()
    out.mkdir(parents=True, exist_ok=True)
    rng = random.Random(seed)
    world = "w0"
    robots = [f"robot{i}" for i in range(n)]
    faults = {"agent_kill": [0, 0], "recorder_drop": [0, 0]}  # kind -> [injected, survived]
    recorders: list[dict] = []  # {"file", "ready", "end", "killed", "gone"}
    rss_samples: list[dict] = []
    max_rss: dict[str, float] = {}
    kills: list[tuple[str, float]] = []
    duration = minutes * 60.0
    load_start = os.getloadavg()[0]
    # The launcher's supervisor, restarting what the launcher's --respawn restarts (agents pinned as
    # it pins them, a recorder on a new file reaching back to its predecessor's death); the soak
    # only kills.
    sup = Supervisor(out / "logs", respawn=("agent", "recorder"), prog="hnrn bench soak")
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    files: list[str] = []

    def sample_rss(t0):
        groups: dict[str, list[float]] = {}
        for name, c in sup.children.items():
            mb = sup.rss_mb(name)
            if mb is None:
                continue
            groups.setdefault(c.role, []).append(mb)
            max_rss[c.role] = max(max_rss.get(c.role, 0.0), mb)
        row = {"t_s": round(time.monotonic() - t0, 1)}
        for role, vals in groups.items():
            row[role] = round(max(vals), 1)
            if role == "agent":
                row["agent_mean"] = round(sum(vals) / len(vals), 1)
        rss_samples.append(row)

    def track_recorder(obs) -> None:
        """A recorder started by the supervisor is ready when its token is seen (after its
        predecessor's token went away)."""
        c = sup.children["recorder"]
        while len(recorders) < c.starts:
            recorders.append({"file": Path(files[len(recorders)]), "ready": None, "end": None, "killed": False,
                              "gone": not recorders})
        rec = recorders[-1]
        if rec["ready"] is None and c.alive():
            live = obs.live(world, "recorder")
            if not rec["gone"]:
                rec["gone"] = not live
            elif live:
                rec["ready"] = time.monotonic()

    def joined_since(obs, robot, t_kill) -> bool:
        return any(e.robot == robot and t > t_kill for t, e in obs.events("joined"))

    world_exit = None
    obs = None
    try:
        sup.spawn("router", "router", ["router", "--listen", endpoint])
        if not wait_for_port("127.0.0.1", port, 15.0):
            raise UserError(f"the router did not come up on {endpoint}: see {out / 'logs' / 'router.log'}")
        obs = FleetObserver(endpoint, [world], clock=True, events=True, cmds=True)
        sup.spawn("recorder", "recorder", recorder_argv(str(out / "rec.mcap"), [world], endpoint, sup, files))
        cpus = agent_cpus(n)
        for i, r in enumerate(robots):
            sup.spawn("agent", r, ["agent", "--robot", r, "--policy", policy, "--policy-options", json.dumps(options),
                                   "--connect", endpoint], cpu=cpus[i], robot=r)
        sup.spawn("world", "world", ["world", "--scenario", scenario, "--seed", str(seed), "--mode", "realtime",
                                     "--episodes", "0", "--startup-timeout", "180", "--wait-for", "recorder",
                                     "--result", str(out / "world.json"), "--connect", endpoint])
        deadline = time.monotonic() + 240
        while not obs.seen.ticks:
            sup.poll()
            track_recorder(obs)
            if time.monotonic() > deadline or not sup.alive("world"):
                raise UserError(f"the soak run did not start: {sup.log_tail('world', 5)}")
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
            sup.poll()
            track_recorder(obs)
            now = time.monotonic()
            if not sup.alive("world"):
                raise UserError(f"the world died during the soak run: {sup.log_tail('world', 5)}")
            if now >= next_rss:
                sample_rss(t0)
                next_rss += rss_every_s
            if now >= next_fault:
                k_fault += 1
                if k_fault % recorder_every == 0 and recorders[-1]["ready"] is not None:
                    faults["recorder_drop"][0] += 1
                    recorders[-1]["end"] = recorders[-1]["killed"] = time.monotonic()
                    sup.kill("recorder")
                else:
                    # not one whose new agent has not joined yet (that would be two faults at once)
                    starting = {v for v, tk in kills if not joined_since(obs, v, tk)}
                    victim = rng.choice([r for r in robots if r not in starting] or robots)
                    faults["agent_kill"][0] += 1
                    kills.append((victim, time.monotonic()))
                    sup.kill(victim)
                next_fault = time.monotonic() + fault_every_s
            if bar is not None:
                bar.n = min(int(duration), int(time.monotonic() - t0))
                bar.refresh()
            time.sleep(0.05)
        if bar is not None:
            bar.close()
        deadline = time.monotonic() + 60.0  # let the last restarted agents join, the last recorder come up
        while time.monotonic() < deadline:
            sup.poll()
            track_recorder(obs)
            if all(joined_since(obs, v, tk) for v, tk in kills) and recorders[-1]["ready"] is not None:
                break
            time.sleep(0.2)
        sample_rss(t0)
        t_stop = time.monotonic()
        code = sup.stop_one("world", 30)
        # A world that had to be killed wrote its threads' stacks (SIGUSR1) last: keep them all.
        world_exit = {"code": code, "stop_s": round(time.monotonic() - t_stop, 1),
                      "log_tail": sup.log_tail("world", 5 if code == 0 else 80)}
        world_stopped = time.monotonic()
        time.sleep(0.5)
        sup.stop(("agent",))
        recorders[-1]["end"] = world_stopped
        sup.stop_one("recorder", 60)
    finally:
        if obs is not None:
            obs.close()
        sup.shutdown()
    fault_windows = [(rec["killed"] - KILL_TAIL_S, nxt["ready"] or float("inf"))
                     for rec, nxt in zip(recorders, recorders[1:]) if rec["killed"]]
    pending_joins = kills
    world_result = json.loads((out / "world.json").read_text()) if (out / "world.json").exists() else {}

    joined = [(t, e.robot) for t, e in obs.events("joined")]
    # A killed agent's robot stands still until its new agent joins: a collision of that robot
    # from the kill to 3 s after the rejoin is one the fault may have caused.
    victim_collisions = 0
    victim_detail = []  # the evidence: when it died, was stopped, rejoined, collided, and with what
    lost_at = [(t, e.robot) for t, e in obs.events("lost")]
    collided_events = obs.events("collided")
    for victim, t_kill in kills:
        t_join = min((t for t, r in joined if r == victim and t >= t_kill), default=float("inf"))
        t_lost = min((t for t, r in lost_at if r == victim and t >= t_kill), default=None)
        for t, e in collided_events:
            if e.robot == victim and t_kill <= t <= t_join + 3.0:
                victim_collisions += 1
                victim_detail.append({"robot": victim, "killed_s": round(t_kill - t0, 2),
                                      "lost_s": round(t_lost - t0, 2) if t_lost is not None else None,
                                      "joined_s": round(t_join - t0, 2) if t_join != float("inf") else None,
                                      "collided_s": round(t - t0, 2), "step": e.step, "episode": e.episode,
                                      "detail": e.detail})
    not_rejoined = []
    for victim, t_restart in pending_joins:
        if any(r == victim and t > t_restart for t, r in joined):
            faults["agent_kill"][1] += 1
        else:
            not_rejoined.append({"robot": victim, "restarted_at_s": round(t_restart - t0, 1)})
    agent_windows: dict[str, list[tuple[float, float]]] = {}
    for victim, t_kill in kills:
        t_join = min((t for t, r in joined if r == victim and t >= t_kill), default=float("inf"))
        agent_windows.setdefault(victim, []).append((t_kill - AGENT_TAIL_S, t_join))
    recorded_total = 0
    per_recorder = []
    recordings = []
    for i, rec in enumerate(recorders):
        ids, ticks, count, torn = _recorded(rec["file"])
        recordings.append((ids, ticks))
        recorded_total += count
        # survived: what the killed one wrote is readable, and its successor came up (token seen)
        if rec["killed"] and count > 0 and i + 1 < len(recorders) and recorders[i + 1]["ready"] is not None:
            faults["recorder_drop"][1] += 1
        per_recorder.append({"file": rec["file"].name, "from_s": round(rec["ready"] - t0, 1) if rec["ready"] else None,
                             "to_s": round(rec["end"] - t0, 1) if rec["end"] else None, "killed": bool(rec["killed"]),
                             "messages": count, "torn_tail": torn})
    book = ledger(obs, recordings, robots, world, fault_windows, agent_windows, t0)
    episodes = world_result.get("episodes", [])
    collisions = sum(int(round(e["metrics"].get("collision_rate", 0) * n)) for e in episodes if "metrics" in e)
    growth = {}
    if len(rss_samples) >= 3:
        base = next((s for s in rss_samples if s["t_s"] >= 60.0), rss_samples[1])
        growth = {k: round(rss_samples[-1][k] - base[k], 1) for k in rss_samples[-1] if k != "t_s" and k in base}
    return {
        "agents": n, "minutes": minutes, "mode": "realtime", "scenario": scenario, "policy": policy,
        "steps": sum(e.get("steps", 0) for e in episodes), "episodes": len(episodes),
        # How the world ended (exit code, seconds its stop took, last log lines): a world that
        # wrote no result file died or hung on the way out, and this says which.
        "world_exit": world_exit, "world_result_written": bool(world_result),
        "world_error": world_result.get("error"),  # what ended a world that failed (it still writes its result)
        "deadline_misses": world_result.get("deadline_misses"),
        "deadline_miss_rate": (world_result["deadline_misses"] / max(1, n * sum(e.get("steps", 0) for e in episodes))
                               if "deadline_misses" in world_result else None),
        "max_rss_mb": {k: round(v, 1) for k, v in max_rss.items()},
        "rss_growth_mb": growth,
        "rss_mb_over_time": rss_samples,
        "messages_published": book["messages_published"], "messages_recorded": recorded_total,
        "messages_lost": book["messages_lost_graceful"] + book["messages_lost_during_faults"],
        "messages_lost_graceful": book["messages_lost_graceful"],
        "messages_lost_during_faults": book["messages_lost_during_faults"],
        "messages_by_topic": book["messages_by_topic"],
        "lost_graceful_at_s": book["lost_graceful_at_s"], "lost_during_faults_at_s": book["lost_during_faults_at_s"],
        "fault_windows_s": [[round(a - t0, 1), round(b - t0, 1)] for a, b in fault_windows],
        "restarts": [d.as_dict() for d in sup.deaths],
        "recordings": per_recorder, "not_rejoined": not_rejoined,
        "faults_injected": sum(v[0] for v in faults.values()),
        "faults_survived": sum(v[1] for v in faults.values()),
        "faults": {k: {"injected": v[0], "survived": v[1]} for k, v in faults.items()},
        "collisions": collisions, "collisions_of_fault_victims": victim_collisions,
        "fault_victim_collisions": victim_detail,
        "collisions_by_what": _collision_kinds([e for _, e in collided_events]),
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
    return 0 if res["faults_survived"] == res["faults_injected"] and res["messages_lost_graceful"] == 0 else 1
