"""The secured deployment across network namespaces: router, world, agents, learner and a rogue
on separate "hosts" joined only by veth links. The rogue can neither drive a robot nor publish
weights (with no credentials it is refused; with a stolen credential of another robot its puts
are dropped by the router), while the legitimate agent's commands and the learner's weights get
through.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import pytest

from deploy.security.acl import Deployment
from deploy.security.make_credentials import write_deployment
from deploy.security.netns_harness import NetnsLab, netns_unavailable, wait_for_log_text

pytestmark = pytest.mark.slow
NODE = [sys.executable, "-m", "deploy.security.node"]
REPO = Path(__file__).resolve().parents[2]


def _lines(path: Path) -> list[dict]:
    return [json.loads(l) for l in path.read_text().splitlines()] if path.exists() else []


def test_rogue_cannot_drive_or_publish_weights_across_namespaces(tmp_path):
    reason = netns_unavailable()
    if reason:
        pytest.skip(reason)
    dep = Deployment(worlds=("w0",), robots=("robot0", "robot1"))
    with NetnsLab(["router", "world", "agents", "learner", "rogue"]) as lab:
        paths = write_deployment(tmp_path / "sec", dep, auth="usrpwd", router_hosts=[lab.addr("router")], router_port=7447)
        logs = {n: open(tmp_path / f"{n}.log", "w") for n in ("router", "world", "agent")}
        router = lab.popen("router", [*NODE, "router", str(paths["router"])], cwd=REPO, stdout=logs["router"], stderr=logs["router"])
        wait_for_log_text(tmp_path / "router.log", router, "router ready", 15.0)
        world = lab.popen("world", [*NODE, "sub", str(paths["world"]), "hnrn/w0/*/cmd_vel", "--out", str(tmp_path / "world.jsonl")],
                          cwd=REPO, stdout=logs["world"], stderr=logs["world"])
        agent = lab.popen("agents", [*NODE, "sub", str(paths["agent-robot0"]), "hnrn/w0/learner/actor", "hnrn/w0/robot0/scan",
                                     "--out", str(tmp_path / "agent.jsonl")], cwd=REPO, stdout=logs["agent"], stderr=logs["agent"])
        wait_for_log_text(tmp_path / "world.log", world, "sub ready", 15.0)
        wait_for_log_text(tmp_path / "agent.log", agent, "sub ready", 15.0)

        stranger = json.loads(paths["agent-robot0"].read_text())
        del stranger["transport"]["auth"]  # no credentials at all
        (tmp_path / "stranger.json5").write_text(json.dumps(stranger))

        def pub(host, conf, key, payload):
            return lab.popen(host, [*NODE, "pub", str(conf), key, "--count", "5", "--payload", payload + "-{i}"], cwd=REPO,
                             stderr=open(tmp_path / f"pub-{payload}.log", "w"))

        pubs = {
            "legit": pub("agents", paths["agent-robot0"], "hnrn/w0/robot0/cmd_vel", "legit"),
            "weights": pub("learner", paths["learner"], "hnrn/w0/learner/actor", "weights"),
            "stolen-drive": pub("rogue", paths["agent-robot1"], "hnrn/w0/robot0/cmd_vel", "stolen"),
            "stolen-weights": pub("rogue", paths["agent-robot1"], "hnrn/w0/learner/actor", "rogueweights"),
            "stolen-scan": pub("rogue", paths["agent-robot1"], "hnrn/w0/robot0/scan", "fakescan"),
            "stranger": pub("rogue", tmp_path / "stranger.json5", "hnrn/w0/robot0/cmd_vel", "stranger"),
        }
        codes = {name: p.wait(timeout=30) for name, p in pubs.items()}
        time.sleep(0.3)
        lab.stop(world)
        lab.stop(agent)
        lab.stop(router)
    assert codes == {"legit": 0, "weights": 0, "stolen-drive": 0, "stolen-weights": 0, "stolen-scan": 0, "stranger": 3}
    world_got = [m["payload"] for m in _lines(tmp_path / "world.jsonl")]
    agent_got = [m["payload"] for m in _lines(tmp_path / "agent.jsonl")]
    assert world_got == [f"legit-{i}" for i in range(5)]
    assert agent_got == [f"weights-{i}" for i in range(5)]
