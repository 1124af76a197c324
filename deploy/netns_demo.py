"""A decentralized deployment on one machine: router, world and groups of agents in separate
Linux network namespaces joined by veth links (`deploy.security.netns_harness.NetnsLab`).

    sudo .venv/bin/python -m deploy.netns_demo --scenario circle-8 --groups 2 [--record run.mcap]

Each namespace is a "host" with its own network stack; the only way between them is the veth
links into one bridge, so every scan, command and token crosses a network interface, exactly as
with the multi-host scripts in deploy/multihost/. The processes are children of the launcher's
supervisor (`deploy.supervisor`), each started through `ip netns exec`. The router listens on its host's address, every
other process connects to that endpoint (the same configs as deploy/zenoh/*.json5). Exits
non-zero with one line when namespaces cannot be created (not root).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

from deploy.supervisor import Supervisor
from hnrn_core.errors import UserError

PORT = 7447


def run_demo(scenario: str, groups: int, seed: int = 0, max_steps: int | None = None, record: str | None = None,
             policy: str = "target", mode: str = "lockstep", timeout_s: float = 300.0, out=sys.stderr) -> dict:
    from deploy.launch import resolve_policy, resolve_scenario
    from deploy.security.netns_harness import NetnsLab, netns_unavailable

    why = netns_unavailable()
    if why:
        raise UserError(f"network namespaces unavailable: {why}")
    scenario, n = resolve_scenario(scenario, None)
    if not 1 <= groups <= n:
        raise UserError(f"--groups must be between 1 and the {n} robots")
    policy, options, warning = resolve_policy(policy, {})
    if warning:
        print(f"netns demo: {warning}", file=out)
    hosts = ["router", "world"] + [f"agents{g}" for g in range(groups)]
    work = Path(tempfile.mkdtemp(prefix="hnrn-netns-"))
    py = sys.executable
    with NetnsLab(hosts) as lab, Supervisor(work, prog="netns demo") as sup:
        router = f"tcp/{lab.addr('router')}:{PORT}"

        def start(host: str, name: str, argv: list[str], robot: str = ""):
            return sup.spawn(argv[0], name, argv, prefix=["ip", "netns", "exec", lab.ns(host)], robot=robot)

        start("router", "router", ["router", "--listen", router])
        if lab.run("router", [py, "-c", f"from services.transport import wait_for_port; import sys; "
                                        f"sys.exit(0 if wait_for_port('{lab.addr('router')}', {PORT}, 15) else 1)"]).returncode:
            raise UserError(f"the router did not come up in its namespace: see {work}/router.log")
        if record:
            start("router", "recorder", ["recorder", "--output", str(Path(record).resolve()), "--connect", router])
        per = -(-n // groups)
        for g in range(groups):
            for i in range(g * per, min(n, (g + 1) * per)):
                start(f"agents{g}", f"robot{i}", ["agent", "--robot", f"robot{i}", "--policy", policy,
                                                   "--policy-options", json.dumps(options), "--connect", router],
                      robot=f"robot{i}")
        result = work / "world-result.json"
        argv = ["world", "--scenario", scenario, "--seed", str(seed), "--mode", mode, "--connect", router,
                "--result", str(result)]
        if max_steps is not None:
            argv += ["--max-steps", str(max_steps)]
        if record:
            argv += ["--wait-for", "recorder"]
        t0 = time.monotonic()
        world = start("world", "world", argv).proc
        deadline = time.monotonic() + timeout_s
        while world.poll() is None:  # one robot's death does not stop the fleet: the world goes on
            for d in sup.poll():
                print(f"netns demo: {d.line()}", file=out)
            if time.monotonic() > deadline:
                raise UserError(f"the world did not finish within {timeout_s:g} s: see {work}/world.log")
            time.sleep(0.1)
        wall = time.monotonic() - t0
        if world.returncode != 0 or not result.exists():
            raise UserError(f"the world failed (code {world.returncode}): see {work}/world.log")
        out_json = json.loads(result.read_text())
        out_json.update({"hosts": {h: lab.addr(h) for h in hosts}, "router": router, "wall_s": wall,
                         "logs": str(work), "groups": groups, "deaths": [d.as_dict() for d in sup.deaths]})
    return out_json


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m deploy.netns_demo", description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="circle-8")
    p.add_argument("--groups", type=int, default=2, help="agent namespaces (robots split evenly)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-steps", type=int, default=None)
    p.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    p.add_argument("--policy", default="hnrn")
    p.add_argument("--record", default=None, metavar="FILE.mcap")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    try:
        res = run_demo(args.scenario, args.groups, args.seed, args.max_steps, args.record, args.policy, args.mode)
    except UserError as exc:
        print(f"netns demo: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(res, default=str))
    else:
        ep = res["episodes"][0]
        print(f"hosts: {res['hosts']} (router {res['router']})")
        print(f"{res['scenario']}: {ep['steps']} steps, metrics {ep['metrics']}")
        print(f"scan->cmd latency p50 {res['latency_ms_p50']:.2f} ms p99 {res['latency_ms_p99']:.2f} ms over veth; logs {res['logs']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
