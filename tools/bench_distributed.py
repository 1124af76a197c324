"""`hnrn bench distributed`: the Zenoh system's own figures, as JSON.

Three measurements in one invocation, all through `deploy.launch` (real processes, loopback):
1. Zenoh itself: a 1.5 KB put -> subscriber -> put back round trip between two processes through
   the same kind of router the system uses (the floor any message path pays);
2. lockstep: `--agents` agent processes, `--steps` steps run to the cap (robots that are done keep
   answering): steps_per_s (after the first 10 steps, and overall), startup_s (launch until every
   agent's liveliness token is seen), agent_rss_mb (max over agents), and matches_in_process
   (final poses == hnrn_core.rollout.run_episode with the same policy and seed, to 1e-9);
3. realtime: the 10 Hz loop for `--realtime-steps` ticks: latency from a robot's scan leaving the
   world to its cmd_vel arriving back, p50/p99, and deadline misses; and each agent's CPU per
   step (`agent_cpu_us_per_step`: the whole process; `agent_step_cpu_us`: the step callback;
   `agent_zenoh_threads_cpu_us`: Zenoh's worker threads; the rest is the callback thread's own
   overhead, the main thread and the garbage collector),
   the load-independent side of the latency: 32 agents woken at once on 2 cores answer after
   about the sum of their steps' CPU / 2. `latency_ms_worst_per_step`: each step's slowest
   answer, over the steps (a p99 over all samples is set by the few slowest steps).
`--repeat N` runs all of it N times and adds a summary: how many runs met each goal, and the
spread of the figures (one run's p99 rests on one or two steps, so judge it over several).
Goals: >= 50 lockstep steps/s with 32 agents, p99 < 20 ms, live < 10 s, < 80 MB/agent.
Every figure but the agents' CPU depends on what else runs: `load_average_1min_at_start` is the
load before the bench starts anything, `load_average_1min` the load at its end (its own included).
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--agents", type=int, default=32)
    parser.add_argument("--steps", type=int, default=300,
                        help="lockstep steps (steps_per_s needs more than 20: the first 10 are warm-up)")
    parser.add_argument("--realtime-steps", type=int, default=100,
                        help="realtime ticks (10 Hz); the first 10 are warm-up, not timed")
    parser.add_argument("--scenario", default=None, help="default random-<agents>")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--policy", default="hnrn")
    parser.add_argument("--weights-dir", default=None, help="HNRN weights (actor.npz, hmm.npz) to use instead of the shipped ones")
    parser.add_argument("--pings", type=int, default=2000, help="Zenoh round trips to time")
    parser.add_argument("--scale-out", default=None, metavar="1,2,4",
                        help="instead: `hnrn train ddpg --distributed` runs with this many world services feeding the trainer; "
                             "experience/s and updates/s for each")
    parser.add_argument("--scale-agents", type=int, default=4, help="agents per world in --scale-out runs")
    parser.add_argument("--scale-duration", type=float, default=40.0, help="seconds per --scale-out run")
    parser.add_argument("--repeat", type=int, default=1, metavar="N",
                        help="run the whole bench N times and add a summary (median/min/max, how many runs met each "
                             "goal): one run's p99 is set by its few slowest steps, so judge it over several")
    parser.add_argument("--pause", type=float, default=20.0, metavar="S",
                        help="seconds between repeated runs (the previous run's 32 agents weigh on the load average)")
    parser.add_argument("--json", action="store_true")


def _echo(endpoint: str) -> int:
    """Child side of the round trip: every sample on bench/ping goes back on bench/pong."""
    from services.transport import ZenohConfig, open_session, stop_on_signals

    stop = stop_on_signals()
    with open_session(ZenohConfig(connect=[endpoint])) as s:
        pub = s.declare_publisher("bench/pong", express=True)
        sub = s.declare_subscriber("bench/ping", lambda sample: pub.put(sample.payload))
        token = s.liveliness().declare_token("bench/echo")
        while not stop.wait(0.2):
            pass
        del sub, token
    return 0


def zenoh_round_trip(pings: int) -> dict:
    from services.transport import ZenohConfig, free_port, open_session, wait_for_port

    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    procs = [subprocess.Popen([sys.executable, "-m", "services.main", "router", "--listen", endpoint],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        if not wait_for_port("127.0.0.1", port, 10):
            raise RuntimeError("router did not start")
        procs.append(subprocess.Popen([sys.executable, "-m", "tools.bench_distributed", "--echo", endpoint]))
        with open_session(ZenohConfig(connect=[endpoint])) as s:
            got = threading.Event()
            sub = s.declare_subscriber("bench/pong", lambda sample: got.set())
            seen = threading.Event()
            live = s.liveliness().declare_subscriber("bench/echo", lambda sample: seen.set(), history=True)
            if not seen.wait(30):
                raise RuntimeError("echo process did not come up")
            pub = s.declare_publisher("bench/ping", express=True)
            payload = bytes(1500)
            lat = []
            for k in range(pings + 50):
                got.clear()
                t = time.perf_counter_ns()
                pub.put(payload)
                if not got.wait(2.0):
                    continue
                if k >= 50:  # warm-up
                    lat.append(time.perf_counter_ns() - t)
            del sub, live
        lat = np.array(lat, float) / 1e6
        return {"zenoh_rtt_ms_p50": float(np.percentile(lat, 50)), "zenoh_rtt_ms_p99": float(np.percentile(lat, 99)),
                "zenoh_rtt_samples": int(lat.size), "zenoh_payload_bytes": 1500}
    finally:
        for p in reversed(procs):
            p.terminate()
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


AGENT_CPU_LINE = re.compile(r"agent (robot\d+): (\d+) steps, (\d+) us CPU per step(?: \((\d+) us in the step callback\))?")
AGENT_ZENOH_LINE = re.compile(r"agent (robot\d+): zenoh threads (\d+) us per step")


def agent_cpu_figures(log_dir: str) -> dict:
    """Per-agent CPU per step from the agents' exit lines (median and max over agents): all of
    the process (Zenoh's threads included) per answered step, and the part spent in the step
    (decode, policy, encode, put), and that of Zenoh's worker threads (rx, tx, app, net: receiving,
    sending, timers). Unlike latency this hardly depends on what else runs."""
    total, in_step, zenoh = [], [], []
    for path in Path(log_dir).glob("*.log"):
        text = path.read_text(errors="replace")
        m = AGENT_CPU_LINE.search(text)
        if m:
            total.append(int(m.group(3)))
            if m.group(4):
                in_step.append(int(m.group(4)))
        z = AGENT_ZENOH_LINE.search(text)
        if z:
            zenoh.append(int(z.group(2)))
    out = {}
    for name, vals in (("agent_cpu_us_per_step", total), ("agent_step_cpu_us", in_step),
                       ("agent_zenoh_threads_cpu_us", zenoh)):
        if vals:
            out[name] = {"median": float(np.median(vals)), "max": max(vals), "agents": len(vals)}
    return out


def in_process_final_pose(scenario: str, seed: int, steps: int, policy: str, options: dict) -> np.ndarray:
    from hnrn_core.policies.registry import make_policy
    from hnrn_core.rollout import run_episode
    from hnrn_core.scenarios import make_scenario
    from hnrn_core.world import World

    ref = run_episode(World(make_scenario(scenario, seed)), make_policy(policy, **options), seed=seed, max_steps=steps)
    return ref.world.state.pose()


def scale_out(worlds_list: list[int], agents: int, duration_s: float, seed: int) -> dict:
    """`hnrn train ddpg --distributed`'s recipe (variant memory, from DDPG's initial actor, no
    evaluation) with k world services of `agents` robots each, for `duration_s` of training:
    the transitions per second that reached the trainer and its DDPG updates per second."""
    import shutil
    import tempfile
    from pathlib import Path

    import torch

    from deploy.train_distributed import fleet_sampler
    from hnrn_core.policies.hazard import HazardModel
    from hnrn_core.policies.hnrn import WEIGHTS_DIR
    from hnrn_core.training.ddpg_loop import Trainer, TrainConfig

    torch.set_num_threads(1)
    hmm = WEIGHTS_DIR / "hmm.npz"
    hazard = HazardModel.load(hmm)
    rows = []
    for k in worlds_list:
        run_dir = Path(tempfile.mkdtemp(prefix=f"hnrn-scale{k}-"))
        cfg = TrainConfig(seed=seed, updates=10**9, max_wall_s=duration_s, worlds=k, scenario_mix=(f"random-{agents}",),
                          variant="memory", learning_starts=1000, eval_every=0, checkpoint_every=0, world_steps=150)
        trainer = Trainer(cfg, hazard, run_dir, sampler=fleet_sampler(cfg, run_dir, hmm, k))
        out = trainer.run()
        fleet = out.get("fleet", {})
        rows.append({"worlds": k, "agents": k * agents, "experience_per_s": fleet.get("experience_per_s"),
                     "updates_per_s": fleet.get("updates_per_s"), "rows": fleet.get("rows"), "updates": out["updates"],
                     "catch_up_steps": fleet.get("catch_up_steps"), "late_rows": fleet.get("late_rows"),
                     "wall_s": round(out["wall_s"], 1)})
        shutil.rmtree(run_dir, ignore_errors=True)
    return {"scale_out": rows, "agents_per_world": agents, "duration_s": duration_s,
            "recipe": "hnrn train ddpg --distributed --variant memory (initial actor, no evaluation, updates_per_step 1)"}


def load_average_1min() -> float | None:
    """The 1-minute load average (None where /proc/loadavg is missing). At the start of a run it
    says what else the machine was running; at the end it includes our own 32 agents."""
    try:
        with open("/proc/loadavg") as f:
            return float(f.read().split()[0])
    except (OSError, ValueError, IndexError):
        return None


def run(args) -> int:
    from hnrn_core.errors import UserError

    if args.scale_out:
        out = scale_out([int(x) for x in args.scale_out.split(",")], args.scale_agents, args.scale_duration, args.seed)
        out["load_average_1min"] = load_average_1min()
        print(json.dumps(out) if args.json else "\n".join(json.dumps(r) for r in out["scale_out"]))
        return 0

    if args.agents < 1 or args.steps < 1:
        raise UserError("--agents and --steps must be >= 1")
    if args.repeat < 1 or args.pause < 0:
        raise UserError("--repeat must be >= 1 and --pause >= 0")
    if args.repeat == 1:
        _print(one_run(args), args.json)
        return 0
    runs, failed = [], []
    for k in range(args.repeat):
        if k:
            time.sleep(args.pause)
        try:
            r = one_run(args)
        except UserError as exc:  # one failed run does not cost the others' figures
            failed.append({"run": k + 1, "error": str(exc)})
            print(f"bench distributed: run {k + 1}/{args.repeat} failed: {exc}", file=sys.stderr)
            continue
        runs.append(r)
        print(f"bench distributed: run {k + 1}/{args.repeat}: {r['steps_per_s']:.1f} steps/s, latency p50 "
              f"{_ms(r['latency_ms_p50'])} p99 {_ms(r['latency_ms_p99'])}, agent CPU "
              f"{r.get('agent_cpu_us_per_step', {}).get('median', float('nan')):.0f} us/step", file=sys.stderr)
    out = {"runs": runs, "failed_runs": failed, "summary": repeat_summary(runs) if runs else None}
    _print(out if args.json else {**(out["summary"] or {}), "failed_runs": failed}, args.json)
    return 1 if failed else 0


def _ms(v) -> str:
    return "n/a" if v is None else f"{v:.1f} ms"


SUMMARY_FIGURES = ("steps_per_s", "latency_ms_p50", "latency_ms_p99", "startup_s", "agent_rss_mb", "zenoh_rtt_ms_p50")


def repeat_summary(runs: list[dict]) -> dict:
    """Over repeated runs: median / min / max of the headline figures (and of each run's median
    agent CPU per step, which the latency follows), and in how many runs each goal held."""
    def spread(values):
        values = [v for v in values if v is not None]
        if not values:
            return None
        return {"median": float(np.median(values)), "min": float(min(values)), "max": float(max(values))}

    out: dict = {"runs": len(runs)}
    for name in SUMMARY_FIGURES:
        out[name] = spread([r.get(name) for r in runs])
    out["agent_cpu_us_per_step"] = spread([r.get("agent_cpu_us_per_step", {}).get("median") for r in runs])
    out["matches_in_process_all"] = all(r.get("matches_in_process") for r in runs)
    goals = runs[0].get("goals_met", {})
    out["goals_met_in_runs"] = {g: sum(bool(r.get("goals_met", {}).get(g)) for r in runs) for g in goals}
    return out


def _print(out: dict, as_json: bool) -> None:
    if as_json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k}: {v}")


def one_run(args) -> dict:
    """One whole bench (round trip, lockstep, realtime) with `args`' settings: its figures."""
    from deploy.launch import LaunchConfig, launch, resolve_policy
    from hnrn_core.errors import UserError

    load_at_start = load_average_1min()  # before our own processes: what else the machine runs
    scenario = args.scenario or f"random-{args.agents}"
    policy, options, warning = resolve_policy(args.policy, {"weights_dir": args.weights_dir} if args.weights_dir else {})
    out: dict = {"agents": args.agents, "scenario": scenario, "policy": policy, "steps": args.steps,
                 "weights_dir": options.get("weights_dir")}
    if warning:
        out["note"] = warning
    out.update(zenoh_round_trip(args.pings))

    lock = launch(LaunchConfig(scenario=scenario, agents=args.agents, seed=args.seed, max_steps=args.steps,
                               policy=policy, policy_options=options, progress=False, extra_world_args=["--no-early-stop"]))
    if lock.returncode != 0:
        raise UserError(f"the lockstep run failed: see {lock.log_dir}")
    ep = lock.worlds[0]["episodes"][0]
    out["steps_per_s"] = ep["steps_per_s_after_10"]
    out["steps_per_s_including_first_10"] = ep["steps"] / ep["wall_s"]
    out["lockstep_steps"] = ep["steps"]
    out["lockstep_deadline_misses"] = lock.worlds[0]["deadline_misses"]
    out["startup_s"] = lock.startup_s
    out["agent_rss_mb"] = lock.agent_rss_mb
    ref = in_process_final_pose(scenario, args.seed, args.steps, policy, options)
    diff = float(np.max(np.abs(np.array(ep["final_pose"]) - ref)))
    out["max_pose_difference_vs_in_process"] = diff
    out["matches_in_process"] = bool(diff <= 1e-9)

    rt = launch(LaunchConfig(scenario=scenario, agents=args.agents, seed=args.seed, max_steps=args.realtime_steps,
                             mode="realtime", policy=policy, policy_options=options, progress=False,
                             extra_world_args=["--no-early-stop"]))
    if rt.returncode != 0:
        raise UserError(f"the realtime run failed: see {rt.log_dir}")
    w = rt.worlds[0]
    out["latency_ms_p50"] = w["latency_ms_p50"]
    out["latency_ms_p99"] = w["latency_ms_p99"]
    out["latency_ms_worst_per_step"] = w["latency_ms_worst_per_step"]  # a p99 is about the slowest few steps
    out["realtime_deadline_misses"] = w["deadline_misses"]
    out["realtime_steps"] = w["episodes"][0]["steps"]
    out["startup_s_realtime_run"] = rt.startup_s
    out.update(agent_cpu_figures(rt.log_dir))  # realtime: each agent woken every 100 ms (cold caches)
    out["latency_p50_over_zenoh_rtt_p50"] = (out["latency_ms_p50"] / out["zenoh_rtt_ms_p50"]
                                             if out["latency_ms_p50"] is not None and out["zenoh_rtt_ms_p50"] else None)
    out["goals_met"] = {
        "steps_per_s>=50": bool(out["steps_per_s"] and out["steps_per_s"] >= 50),
        "latency_p99<20ms": bool(out["latency_ms_p99"] is not None and out["latency_ms_p99"] < 20),
        "startup<10s": bool(out["startup_s"] is not None and out["startup_s"] < 10),
        "agent_rss<80MB": bool(out["agent_rss_mb"] is not None and out["agent_rss_mb"] < 80),
    }
    out["load_average_1min_at_start"] = load_at_start
    out["load_average_1min"] = load_average_1min()
    return out


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--echo":
        sys.exit(_echo(sys.argv[2]))
    p = argparse.ArgumentParser(prog="python -m tools.bench_distributed")
    add_arguments(p)
    sys.exit(run(p.parse_args()))
