"""`hnrn replay FILE.mcap`: re-publish a recording on Zenoh, draw it, or verify it.

- default: re-publish every message on its key at the recorded pace (`--speed X` faster), with
  the same (sim time, step, episode) attachment, so Foxglove or any subscriber sees the run again;
- `--render out.png`: every robot's trajectory over the arena, obstacles and targets;
- `--verify`: re-simulate each episode in-process from the recorded scenario and seed, applying
  the recorded commands (the `applied_*` command carried by each state), and report the largest
  divergence of the poses from the recorded ones (0 means the world is reproducible bit for bit);
- `--recover`: read a file whose writer was killed (no summary/footer): every complete chunk is
  kept, `--output FIXED.mcap` writes them to a valid file.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from hnrn_core.errors import UserError


@dataclass
class EpisodeRecord:
    episode: int
    world: str = ""
    """The world service that ran it (the key's second part): worlds number their episodes
    each from 0, so a recording of several worlds holds several episodes 0."""
    info: dict = field(default_factory=dict)
    """The world's episode_start detail: scenario, seed, n_robots, mode, dt_s, max_steps, backend."""
    end: dict | None = None
    states: dict = field(default_factory=dict)
    """(step, robot index) -> RobotState."""
    commands: dict = field(default_factory=dict)
    """(step, robot index) -> CmdVel (the agent's answer)."""
    lost: dict = field(default_factory=dict)
    """robot index -> step at which the world marked it lost."""
    presence: list = field(default_factory=list)
    """(step, robot index, "lost" or "joined") in order: a restarted agent's robot drives again."""

    def poses(self) -> np.ndarray:
        """(steps+1, N, 3) recorded poses; NaN where a state is missing."""
        n = int(self.info.get("n_robots") or 1 + max(i for _, i in self.states))
        t = 1 + max(s for s, _ in self.states)
        out = np.full((t, n, 3), np.nan)
        for (s, i), st in self.states.items():
            out[s, i] = (st.x, st.y, st.yaw)
        return out


@dataclass
class Recording:
    path: str
    episodes: dict[tuple[str, int], EpisodeRecord]
    """(world, episode) -> what was recorded of it."""
    messages: int
    truncated: bool
    problem: str | None
    raw: list | None = None
    """(topic, schema name, encoding, log_time, publish_time, sequence, data), for re-publishing."""


def label(key: tuple[str, int]) -> str:
    """How a report names a recorded episode: `w0 episode 3`."""
    return f"{key[0]} episode {key[1]}"


def iter_raw(path: str, recover: bool):
    """(schema, channel, message) in file order; in recovery mode stop quietly at the damage."""
    from mcap.exceptions import McapError
    from mcap.reader import NonSeekingReader, make_reader

    f = open(path, "rb")
    try:
        if recover:
            reader = NonSeekingReader(f, validate_crcs=True)
            it = reader.iter_messages(log_time_order=False)
            while True:
                try:
                    item = next(it)
                except StopIteration:
                    return
                except Exception as exc:  # the torn tail of a killed writer
                    yield ("damage", str(exc) or type(exc).__name__)
                    return
                yield item
        else:
            try:
                reader = make_reader(f)
                yield from reader.iter_messages(log_time_order=False)
            except (McapError, EOFError, ValueError) as exc:
                raise UserError(f"{path} cannot be read ({type(exc).__name__}: {exc}): "
                                f"if its writer was killed, pass --recover") from None
    finally:
        f.close()


def load(path: str, recover: bool = False, keep_raw: bool = False) -> Recording:
    from services import messages as msg

    episodes: dict[tuple[str, int], EpisodeRecord] = {}
    raw = [] if keep_raw else None
    count = 0
    truncated = False
    problem = None
    try:
        source = iter_raw(path, recover)
        for item in source:
            if item[0] == "damage":
                truncated, problem = True, item[1]
                break
            schema, channel, message = item
            count += 1
            topic = channel.topic
            if raw is not None:
                raw.append((topic, schema.name if schema else "", channel.message_encoding,
                            message.log_time, message.publish_time, message.sequence, message.data))
            suffix = topic.rsplit("/", 1)[-1]
            try:
                world = msg.parse_key(topic)[0]
                if suffix == "state":
                    s = msg.decode_state(message.data, topic)
                    ep = episodes.setdefault((world, s.episode), EpisodeRecord(s.episode, world))
                    ep.states[(s.step, msg.robot_index(s.robot))] = s
                elif suffix == "cmd_vel":
                    c = msg.decode_cmd_vel(message.data, topic)
                    ep = episodes.setdefault((world, c.episode), EpisodeRecord(c.episode, world))
                    ep.commands[(c.step, msg.robot_index(c.robot))] = c
                elif suffix == "events":
                    e = msg.decode_event(message.data, topic)
                    ep = episodes.setdefault((world, e.episode), EpisodeRecord(e.episode, world))
                    if e.kind == "episode_start":
                        ep.info = e.detail
                    elif e.kind == "episode_end":
                        ep.end = e.detail
                    elif e.kind == "lost" and e.robot:
                        ep.lost.setdefault(msg.robot_index(e.robot), e.step)
                        ep.presence.append((e.step, msg.robot_index(e.robot), "lost"))
                    elif e.kind == "joined" and e.robot and msg.robot_index(e.robot) in ep.lost:
                        ep.presence.append((e.step, msg.robot_index(e.robot), "joined"))
            except msg.DecodeError:
                continue  # a foreign or broken message: not part of the replayed episode
    except FileNotFoundError:
        raise UserError(f"recording {path} not found") from None
    return Recording(path, episodes, count, truncated, problem, raw)


# ------------------------------------------------------------------------------------------
# --verify

def verify_episode(ep: EpisodeRecord) -> dict:
    """Re-simulate from the recorded scenario/seed with the recorded applied commands."""
    from hnrn_core.scenarios import make_scenario
    from services.world import make_world

    if not ep.info:
        return {"world": ep.world, "episode": ep.episode, "verified": False, "reason": "no episode_start event recorded"}
    scenario = make_scenario(ep.info["scenario"], int(ep.info["seed"]))
    world = make_world(ep.info.get("backend", "fast"), scenario)
    recorded = ep.poses()
    n = scenario.n_robots
    steps = recorded.shape[0] - 1
    worst, worst_step, missing = 0.0, None, 0
    agent_vs_applied = 0.0
    for k in range(steps + 1):
        pose = world.state.pose()
        row = recorded[k]
        ok = ~np.isnan(row[:, 0])
        missing += int((~ok).sum())
        if ok.any():
            d = np.abs(pose[ok] - row[ok])
            d[:, 2] = np.abs(np.angle(np.exp(1j * (pose[ok, 2] - row[ok, 2]))))
            err = float(d.max())
            if err > worst:
                worst, worst_step = err, k
        if k == steps:
            break
        for at, i, what in ep.presence:
            if at != k or i >= n:
                continue
            st = world.state
            if what == "lost" and not st.done[i]:
                world.mark_lost(i)
            elif what == "joined" and st.lost[i] and not (st.arrived[i] or st.collided[i]):
                st.lost[i] = False  # as the world does when a restarted agent takes its robot back
                st.done_step[i] = -1
        cmd = np.zeros((n, 2))
        for i in range(n):
            nxt = ep.states.get((k + 1, i))
            if nxt is not None:
                cmd[i] = (nxt.applied_v_mps, nxt.applied_w_rps)
            c = ep.commands.get((k, i))
            if c is not None and nxt is not None and not world.state.done[i] and ep.info.get("mode") == "lockstep":
                agent_vs_applied = max(agent_vs_applied, abs(c.v_mps - cmd[i, 0]), abs(c.w_rps - cmd[i, 1]))
        cmd[world.state.done] = 0.0
        world.step(cmd)
    return {"world": ep.world, "episode": ep.episode, "scenario": ep.info["scenario"], "seed": ep.info["seed"], "steps": steps,
            "max_divergence": worst, "first_worst_step": worst_step, "missing_states": missing,
            "lockstep_agent_vs_applied": agent_vs_applied, "verified": worst <= 1e-9 and missing == 0}


# ------------------------------------------------------------------------------------------
# --render

def render(rec: Recording, out: str, episode: int | None = None) -> str:
    """Trajectories of one episode over the arena, drawn by `tools.drawing`: `draw_episode`
    when the scenario is known and every pose was recorded, else `draw_tracks` (what the file holds)."""
    from hnrn_core.scenarios import make_scenario
    from tools.drawing import draw_episode, draw_tracks

    if not rec.episodes:
        raise UserError(f"{rec.path} holds no robot states to draw")
    keys = sorted(rec.episodes) if episode is None else sorted(k for k in rec.episodes if k[1] == episode)
    if not keys:
        raise UserError(f"{rec.path} holds no episode {episode}: it has {', '.join(label(k) for k in sorted(rec.episodes))}")
    ep = rec.episodes[keys[0]]
    poses = ep.poses()
    scenario = make_scenario(ep.info["scenario"], int(ep.info["seed"])) if ep.info else None
    last = max(s for s, _ in ep.states)
    m = (ep.end or {}).get("metrics", {})
    title = f"{ep.info.get('scenario', '?')} seed {ep.info.get('seed', '?')}, {last} steps ({ep.info.get('mode', '?')}, recorded)"
    if scenario is not None and not np.isnan(poses).any():
        status = np.array([ep.states[(last, i)].status for i in range(scenario.n_robots)])
        sub = (f"success {m.get('success')}, collision rate {m.get('collision_rate', float('nan')):.2f}, "
               f"robots arrived {m.get('robot_success_rate', float('nan')):.2f}") if m else None
        return str(draw_episode(scenario, poses, out, title=title, subtitle=sub, arrived=status == 1, collided=status == 2))
    if m:
        title += f": success {m.get('success')}, collisions {m.get('collision_rate', 0):.2f}"
    finals = [ep.states.get((last, i)) for i in range(poses.shape[1])]
    draw_tracks(out, poses, title, scenario=scenario, finals=finals)
    return out


# ------------------------------------------------------------------------------------------
# re-publishing and repair

def republish(rec: Recording, speed: float, endpoint: list[str], listen: list[str]) -> int:
    import zenoh

    from services import messages as msg
    from services.transport import ZenohConfig, open_session, stop_on_signals

    stop = stop_on_signals()
    zc = ZenohConfig(mode="router" if listen else "client", connect=[] if listen else endpoint, listen=listen)
    rows = sorted(rec.raw, key=lambda r: r[3])
    episode = 0
    sent = 0
    with open_session(zc) as session:
        pubs = {}
        t_wall0 = time.monotonic()
        t_rec0 = rows[0][3] if rows else 0
        for topic, schema, encoding, log_time, publish_time, sequence, data in rows:
            if stop.is_set():
                break
            due = t_wall0 + (log_time - t_rec0) / 1e9 / speed
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            if topic.endswith("/events"):
                try:
                    episode = msg.decode_event(data, topic).episode
                except msg.DecodeError:
                    pass
            pub = pubs.get(topic)
            if pub is None:
                enc = f"application/protobuf;{schema}" if schema else "application/octet-stream"
                # BLOCK, as the live services' recorded streams: a replay at --speed 20 sends in
                # bursts, and the default (drop when the queue is full) lost messages in them.
                pub = pubs[topic] = session.declare_publisher(topic, encoding=zenoh.Encoding(enc),
                                                              congestion_control=zenoh.CongestionControl.BLOCK)
            pub.put(data, attachment=msg.encode_attachment(publish_time, sequence, episode))
            sent += 1
    return sent


def write_recovered(rec: Recording, out: str) -> int:
    from mcap.writer import Writer

    from services import messages as msg

    with open(out, "wb") as f:
        w = Writer(f)
        w.start(library="hnrn-replay-recover")
        schemas, channels = {}, {}
        for topic, schema, encoding, log_time, publish_time, sequence, data in rec.raw:
            cid = channels.get(topic)
            if cid is None:
                mt = msg.message_type_for_key(topic)
                sid = 0
                if mt is not None:
                    sid = schemas.get(mt.schema_name)
                    if sid is None:
                        sid = schemas[mt.schema_name] = w.register_schema(mt.schema_name, "protobuf", mt.schema_data)
                cid = channels[topic] = w.register_channel(topic, encoding, sid)
            w.add_message(cid, log_time=log_time, data=data, publish_time=publish_time, sequence=sequence)
        w.finish()
    return len(rec.raw)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE.mcap")
    parser.add_argument("--speed", type=float, default=1.0, help="re-publish X times faster than recorded")
    parser.add_argument("--render", default=None, metavar="OUT.png", help="draw the trajectories instead of re-publishing")
    parser.add_argument("--verify", action="store_true", help="re-simulate from the recorded seed and commands, report divergence")
    parser.add_argument("--recover", action="store_true", help="read a file whose recorder was killed (no summary)")
    parser.add_argument("--output", default=None, metavar="FIXED.mcap", help="with --recover: write what was recovered here")
    parser.add_argument("--episode", type=int, default=None, help="which episode to draw (default the first)")
    parser.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                        help="re-publish through this router (default tcp/127.0.0.1:7447)")
    parser.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                        help="be the router yourself, listening here (subscribers connect to it)")
    parser.add_argument("--json", action="store_true")


def run(args) -> int:
    if args.speed <= 0:
        raise UserError(f"--speed must be > 0, got {args.speed}")
    publish = not (args.render or args.verify or args.output)
    rec = load(args.file, recover=args.recover, keep_raw=publish or bool(args.output))
    report: dict = {"file": args.file, "messages": rec.messages, "episodes": len(rec.episodes)}
    if rec.truncated:
        report["truncated"] = True
        report["damage"] = rec.problem
    if args.recover:
        ends = [r[3] for r in rec.raw] if rec.raw else []
        report["recovered_until_log_time_ns"] = max(ends) if ends else None
    if args.output:
        if not args.recover:
            raise UserError("--output writes a recovered copy: use it with --recover")
        report["written"] = write_recovered(rec, args.output)
        report["output"] = args.output
    if args.render:
        report["render"] = render(rec, args.render, args.episode)
    rc = 0
    if args.verify:
        results = [verify_episode(ep) for _, ep in sorted(rec.episodes.items())]
        report["verify"] = results
        rc = 0 if results and all(r["verified"] for r in results) else 1
        for r in results if results else [{"world": "", "episode": None, "verified": False, "reason": "no episode recorded"}]:
            if not r["verified"]:
                why = r.get("reason") or (f"re-simulation diverges by up to {r['max_divergence']:.3g} (first at step "
                                          f"{r['first_worst_step']}), {r['missing_states']} states missing")
                print(f"hnrn replay: NOT verified: {r['world']} episode {r['episode']} of {args.file}: {why}; the recording does not "
                      f"match a re-simulation of its seed and applied commands", file=sys.stderr)
    if publish:
        report["republished"] = republish(rec, args.speed, args.connect or ["tcp/127.0.0.1:7447"], args.listen or [])
    if args.json:
        print(json.dumps(report, default=str))
    else:
        for k, v in report.items():
            if k == "verify":
                for r in v:
                    print(f"verify {r['world']} episode {r['episode']}: "
                          + ", ".join(f"{a}={b}" for a, b in r.items() if a not in ("world", "episode")))
            else:
                print(f"{k}: {v}")
    return rc
