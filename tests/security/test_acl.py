"""The router ACL: unit checks on the generated rules, then real sessions on loopback.

The loopback tests open a router and clients in this process from the files
`make_credentials` writes, and check who receives what: only the owner's commands reach the
world, only the learner's weights reach an agent, and bad credentials are refused.
"""

from __future__ import annotations

import json
import socket
import time

import pytest
import zenoh

from deploy.security.acl import Deployment, build_acl
from deploy.security.make_credentials import write_deployment

DEP = Deployment(worlds=("w0",), robots=("robot0", "robot1"))


def _rules_of(acl: dict, user: str, flow: str, message: str) -> list[str]:
    subj = {s["id"] for s in acl["subjects"] if user in s.get("usernames", [])}
    rule_ids = {r for p in acl["policies"] if subj & set(p["subjects"]) for r in p["rules"]}
    return [k for r in acl["rules"] if r["id"] in rule_ids and flow in r["flows"] and message in r["messages"]
            for k in r["key_exprs"]]


def _may(acl, user, flow, message, key) -> bool:
    return any(zenoh.KeyExpr(rule).intersects(zenoh.KeyExpr(key)) for rule in _rules_of(acl, user, flow, message))


def test_only_the_owner_may_publish_a_robots_command_and_only_the_world_its_scan():
    acl = build_acl(DEP)
    assert acl["default_permission"] == "deny"
    users = DEP.users()
    for r in DEP.robots:
        for key in (f"hnrn/w0/{r}/cmd_vel", f"hnrn/w0/{r}/experience"):
            assert [u for u in users if _may(acl, u, "ingress", "put", key)] == [DEP.agent_user("w0", r)]
        for key in (f"hnrn/w0/{r}/scan", f"hnrn/w0/{r}/pose", f"hnrn/w0/{r}/goal"):
            assert [u for u in users if _may(acl, u, "ingress", "put", key)] == ["world"]
            receivers = {u for u in users if _may(acl, u, "egress", "put", key)}
            assert receivers == {"recorder", DEP.agent_user("w0", r)}
    assert [u for u in users if _may(acl, u, "ingress", "put", "hnrn/w0/learner/actor")] == ["learner"]
    assert [u for u in users if _may(acl, u, "ingress", "put", "hnrn/w0/learner/consumed")] == ["learner"]
    assert {u for u in users if _may(acl, u, "egress", "put", "hnrn/w0/learner/consumed")} == {"world", "recorder"}
    assert [u for u in users if _may(acl, u, "ingress", "put", "hnrn/w0/clock")] == ["world"]
    assert not any(_may(acl, "recorder", "ingress", "put", k) for k in ("hnrn/w0/robot0/cmd_vel", "hnrn/w0/clock"))


def test_one_identity_per_robot_and_world():
    dep = Deployment(worlds=("a", "b"), robots=("robot0",))
    assert len(set(dep.users())) == len(dep.users()) == 5
    acl = build_acl(dep)
    assert not _may(acl, dep.agent_user("a", "robot0"), "ingress", "put", "hnrn/b/robot0/cmd_vel")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _conf(path, timeout_ms=3000):
    conf = zenoh.Config.from_file(str(path))
    if json.loads(conf.get_json("mode")) == "client":
        conf.insert_json5("connect/timeout_ms", str(timeout_ms))
        conf.insert_json5("connect/exit_on_failure", "true")
    return conf


def _exercise(paths) -> tuple[list, list]:
    """World and robot0 subscribe; robot0, a robot1 impostor and the learner publish."""
    to_world, to_agent = [], []
    with zenoh.open(_conf(paths["router"])):
        with zenoh.open(_conf(paths["world"])) as world, zenoh.open(_conf(paths["agent-robot0"])) as a0, \
                zenoh.open(_conf(paths["agent-robot1"])) as a1, zenoh.open(_conf(paths["learner"])) as learner:
            subs = [world.declare_subscriber("hnrn/w0/*/cmd_vel", lambda s: to_world.append(str(s.key_expr) + "=" + s.payload.to_bytes().decode())),
                    a0.declare_subscriber("hnrn/w0/learner/actor", lambda s: to_agent.append(s.payload.to_bytes().decode())),
                    # an agent asking for everything gets nothing beyond its own keys
                    a1.declare_subscriber("hnrn/**", lambda s: to_agent.append("leak:" + str(s.key_expr) + "=" + s.payload.to_bytes().decode()))]
            time.sleep(0.4)
            a0.put("hnrn/w0/robot0/cmd_vel", b"own")
            a1.put("hnrn/w0/robot0/cmd_vel", b"impostor")
            a1.put("hnrn/w0/learner/actor", b"rogue-weights")
            learner.put("hnrn/w0/learner/actor", b"weights")
            a1.put("hnrn/w0/robot1/cmd_vel", b"own1")
            time.sleep(0.4)
            for s in subs:
                s.undeclare()
    return sorted(to_world), to_agent


@pytest.mark.parametrize("auth", ["usrpwd", "tls"])
def test_acl_on_loopback(tmp_path, auth):
    paths = write_deployment(tmp_path, DEP, auth=auth, router_hosts=["127.0.0.1"], router_port=_free_port(),
                             listen_host="127.0.0.1")
    to_world, to_agent = _exercise(paths)
    assert to_world == ["hnrn/w0/robot0/cmd_vel=own", "hnrn/w0/robot1/cmd_vel=own1"]
    # robot1's `hnrn/**` subscriber sees only its own puts (delivered inside its session), nothing routed
    leaks = sorted(m for m in to_agent if m.startswith("leak:"))
    assert leaks == ["leak:hnrn/w0/learner/actor=rogue-weights", "leak:hnrn/w0/robot0/cmd_vel=impostor",
                     "leak:hnrn/w0/robot1/cmd_vel=own1"]
    assert [m for m in to_agent if not m.startswith("leak:")] == ["weights"]


def test_bad_password_is_refused(tmp_path):
    paths = write_deployment(tmp_path, DEP, auth="usrpwd", router_port=_free_port(), listen_host="127.0.0.1")
    conf = _conf(paths["agent-robot0"], timeout_ms=1500)
    conf.insert_json5("transport/auth/usrpwd/password", '"guess"')
    with zenoh.open(_conf(paths["router"])):
        with pytest.raises(zenoh.ZError):
            zenoh.open(conf)


def test_every_topic_of_the_message_module_has_exactly_one_publishing_role():
    from services import messages as msg

    acl = build_acl(DEP)
    keys = [msg.robot_key("w0", "robot1", t) for t in msg.ROBOT_TOPICS] + [msg.world_key("w0", t) for t in msg.WORLD_TOPICS]
    keys += [msg.actor_key("w0"), msg.consumed_key("w0")]
    for key in keys:
        assert len([u for u in DEP.users() if _may(acl, u, "ingress", "put", key)]) == 1, key
    for who in ("robot0", "learner", "recorder"):
        key = msg.alive_key("w0", who)
        owners = [u for u in DEP.users() if _may(acl, u, "ingress", "liveliness_token", key)]
        assert owners == [{"robot0": DEP.agent_user("w0", "robot0")}.get(who, who)]


def test_a_late_recorder_gets_the_worlds_history_through_the_acl_and_nothing_from_an_impostor(tmp_path):
    """zenoh-ext history through the ACL router: the recorder fetches what the world published
    before it started (cache under `<key>/@adv`); robot1's agent offering a cache for robot0's
    commands gets none of it to the recorder."""
    import zenoh.ext as zx

    from services.transport import declare_recorded_publisher

    paths = write_deployment(tmp_path, DEP, auth="usrpwd", router_hosts=["127.0.0.1"], router_port=_free_port(),
                             listen_host="127.0.0.1")
    with zenoh.open(_conf(paths["router"])):
        with zenoh.open(_conf(paths["world"])) as world, zenoh.open(_conf(paths["agent-robot1"])) as a1, \
                zenoh.open(_conf(paths["recorder"])) as rec:
            drop = zenoh.CongestionControl.DROP
            state = declare_recorded_publisher(world, "hnrn/w0/robot0/state", None, drop)
            rogue = declare_recorded_publisher(a1, "hnrn/w0/robot0/cmd_vel", None, drop)
            for k in range(5):
                state.put(f"s{k}".encode())
                rogue.put(f"rogue{k}".encode())
            time.sleep(0.3)
            sub = zx.declare_advanced_subscriber(rec, "hnrn/**", zenoh.handlers.FifoChannel(1000),
                                                 history=zx.HistoryConfig(detect_late_publishers=False, max_age=10.0),
                                                 recovery=zx.RecoveryConfig(periodic_queries=None, heartbeat=True))
            got = []
            deadline = time.monotonic() + 5.0
            while time.monotonic() < deadline and len(got) < 5:
                s = sub.try_recv()
                if s is None:
                    time.sleep(0.02)
                    continue
                got.append(f"{s.key_expr}={s.payload.to_bytes().decode()}")
            time.sleep(0.3)
            while (s := sub.try_recv()) is not None:
                got.append(f"{s.key_expr}={s.payload.to_bytes().decode()}")
            sub.undeclare()
    assert got == [f"hnrn/w0/robot0/state=s{k}" for k in range(5)], got
