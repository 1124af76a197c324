"""The real services on the secured deployment, each on its own network namespace "host":
router with the ACL (mutual TLS), world, recorder, two agents, and a rogue holding robot1's stolen
certificate that answers every tick with a step-matched full-speed command for robot0 and with
actor weights. The lockstep episode must equal the in-process one (no rogue command applied,
none even reached the world), the recording must hold robot0's commands from its own agent
only, and a stranger without a certificate must not get a session at all.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from deploy.security.acl import Deployment
from deploy.security.make_credentials import write_deployment
from deploy.security.netns_harness import NetnsLab, netns_unavailable, wait_for_log_text

pytestmark = pytest.mark.slow
REPO = Path(__file__).resolve().parents[2]
PY = sys.executable
PORT = 7447
STEPS = 80


def test_secured_run_across_namespaces_ignores_a_rogue_with_a_stolen_certificate(tmp_path):
    reason = netns_unavailable()
    if reason:
        pytest.skip(reason)
    from hnrn_core.policies.registry import make_policy
    from hnrn_core.rollout import run_scenario

    dep = Deployment(worlds=("w0",), robots=("robot0", "robot1"))
    with NetnsLab(["router", "world", "agents", "rogue"], tag=f"sec{tmp_path.name[-6:]}") as lab:
        paths = write_deployment(tmp_path / "sec", dep, auth="tls", router_hosts=[lab.addr("router")], router_port=PORT)
        ep = f"tls/{lab.addr('router')}:{PORT}"
        procs, logs = {}, {}

        def start(host, name, argv):
            logs[name] = tmp_path / f"{name}.log"
            procs[name] = lab.popen(host, argv, cwd=REPO, stdout=open(logs[name], "wb"), stderr=subprocess.STDOUT)
            return procs[name]

        def serve(host, name, role, identity, *argv):
            extra = ["--listen", ep] if role == "router" else ["--connect", ep]
            return start(host, name, [PY, "-m", "services.main", role, "--zenoh-config", str(paths[identity]), *extra, *argv])

        serve("router", "router", "router", "router")
        wait_for_log_text(logs["router"], procs["router"], "listening", 60.0)
        mcap = tmp_path / "run.mcap"
        serve("router", "recorder", "recorder", "recorder", "--output", str(mcap))
        for r in dep.robots:
            serve("agents", r, "agent", dep.agent_user("w0", r), "--robot", r, "--policy", "target")
        rogue = start("rogue", "rogue", [PY, "-m", "deploy.security.node", "rogue", str(paths["agent-robot1"]),
                                         "--victim", "robot0", "--seconds", "120"])
        wait_for_log_text(logs["rogue"], rogue, "rogue ready", 60.0)
        stranger = json.loads(paths["agent-robot0"].read_text())
        del stranger["transport"]["link"]["tls"]["connect_certificate"]
        del stranger["transport"]["link"]["tls"]["connect_private_key"]
        (tmp_path / "stranger.json5").write_text(json.dumps(stranger))
        stranger_run = lab.run("rogue", [PY, "-m", "deploy.security.node", "pub", str(tmp_path / "stranger.json5"),
                                         "hnrn/w0/robot0/cmd_vel", "--count", "1"], cwd=REPO, capture_output=True, timeout=60)
        world = serve("world", "world", "world", "world", "--scenario", "random-2", "--seed", "0", "--max-steps",
                      str(STEPS), "--wait-for", "recorder", "--result", str(tmp_path / "world.json"))
        assert world.wait(180) == 0, logs["world"].read_text()[-2000:]
        time.sleep(0.5)
        for name in ("robot0", "robot1", "recorder"):
            assert lab.stop(procs[name], timeout=20) == 0, logs[name].read_text()[-2000:]
        lab.stop(rogue)
        lab.stop(procs["router"])
    assert stranger_run.returncode == 3, stranger_run.stderr[-500:]
    rogue_report = json.loads(logs["rogue"].read_text().strip().splitlines()[-1])
    assert rogue_report["ticks_seen"] >= 20 and rogue_report["sent"] >= 80  # it really tried
    result = json.loads((tmp_path / "world.json").read_text())
    assert result["rejected"] == {}  # the router dropped the rogue's puts: none reached the world
    ep0 = result["episodes"][0]
    ref = run_scenario("random-2", make_policy("target"), 0, max_steps=STEPS)
    assert ep0["steps"] == ref.world.state.step
    np.testing.assert_allclose(np.array(ep0["final_pose"]), ref.world.state.pose(), atol=1e-9, rtol=0)
    from mcap.reader import make_reader
    from services import messages as msg

    with open(mcap, "rb") as f:
        cmds = [msg.decode_cmd_vel(m.data, c.topic) for _, c, m in make_reader(f).iter_messages(topics=["hnrn/w0/robot0/cmd_vel"])]
    assert len(cmds) == len({(c.episode, c.step) for c in cmds}) >= 10  # one per step: the agent's
    assert not any(c.v_mps == 1.0 and c.w_rps == 1.0 for c in cmds)
