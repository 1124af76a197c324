"""Zenoh access control for a multi-host HNRN deployment, built from the list of roles.

Every process except the router is a Zenoh *client* of one router, so every message crosses the
router and its ACL; a stranger cannot bypass it by connecting to a peer. The router's default is
`deny`; each role gets exactly the keys its part of the data flow needs:

- agent of robot R: publishes only `hnrn/<w>/R/cmd_vel`, `.../experience` and `.../diagnostics`
  (its rejected-input counts), holds its
  liveliness token under `hnrn/<w>/R/...`, subscribes only to its own scan/pose/goal, the clock and
  the actor weights;
- world: the only publisher of scans, poses, goals, the clock and its events/diagnostics;
  subscribes to the commands, the liveliness tokens and the learner's progress (`consumed`);
- learner: the only publisher of actor weights and of its progress; subscribes to experience;
- recorder: subscribes to everything, publishes nothing; it alone may query the publishers'
  caches (zenoh-ext history/recovery, `<key>/@adv/**`), and each publisher may answer only with
  its own keys.

Identities are usernames (user/password authentication) or TLS certificate common names (mutual
TLS); the same names serve both, see `make_credentials.py`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

PUT = ["put"]
SUB = ["declare_subscriber"]
TOKEN = ["liveliness_token"]
LIVE_SUB = ["declare_liveliness_subscriber", "liveliness_query"]
ADV = "@adv/**"
"""zenoh-ext's machinery under a recorded stream's key (`services.transport.declare_recorded_publisher`):
the publisher's liveliness token, cache queryable and heartbeat puts live on `<key>/@adv/pub/...`;
the recorder's history and recovery queries and heartbeat subscription on `hnrn/**/@adv/**`
(`**` never matches an `@` chunk, so these need rules of their own)."""
ANY_ADV = f"hnrn/**/{ADV}"

# Who publishes which topic of `services/keys.py`; a test checks that every
# topic there has its publisher here.
WORLD_ROBOT_KEYS = ("scan", "pose", "goal", "state")
WORLD_KEYS = ("clock", "events", "scene", "diagnostics")
AGENT_PUBLISHES = ("cmd_vel", "experience", "diagnostics")
AGENT_SUBSCRIBES = ("scan", "pose", "goal", "state")
LEARNER_KEY = "learner/actor"
CONSUMED_KEY = "learner/consumed"
"""The learner's progress through a world's experience (a paced world waits for it)."""
ALIVE = "alive"
"""Liveliness tokens: `hnrn/<w>/<robot>/alive`, `hnrn/<w>/learner/alive`, `hnrn/<w>/recorder/alive`."""


@dataclass(frozen=True)
class Deployment:
    """Who is in the deployment: worlds, robots per world, and the names of the infrastructure roles."""

    worlds: tuple[str, ...] = ("w0",)
    robots: tuple[str, ...] = ("robot0",)
    world_user: str = "world"
    learner_user: str = "learner"
    recorder_user: str = "recorder"
    agent_prefix: str = "agent-"
    extra: dict = field(default_factory=dict)

    def agent_user(self, world: str, robot: str) -> str:
        """One identity per (world, robot): a stolen agent credential drives at most one robot."""
        return f"{self.agent_prefix}{world}-{robot}" if len(self.worlds) > 1 else f"{self.agent_prefix}{robot}"

    def users(self) -> list[str]:
        agents = [self.agent_user(w, r) for w in self.worlds for r in self.robots]
        return [self.world_user, self.learner_user, self.recorder_user, *agents]


def _rule(rule_id: str, flow: str, messages: list[str], keys: list[str]) -> dict:
    return {"id": rule_id, "permission": "allow", "flows": [flow], "messages": messages, "key_exprs": keys}


def _recorded(user: str, keys: list[str]) -> list[dict]:
    """What a publisher of recorded streams `keys` needs for zenoh-ext: its token, cache
    queryable and heartbeats under each key's `@adv`, replies with its own samples, and to be
    asked (the recorder's queries; only the recorder may send them)."""
    adv = [f"{k}/{ADV}" for k in keys]
    return [
        _rule(f"{user}:adv-declare", "ingress", TOKEN + ["declare_queryable", "put"], adv),
        _rule(f"{user}:adv-reply", "ingress", ["reply"], keys + adv),
        _rule(f"{user}:adv-asked", "egress", ["query"], [ANY_ADV]),
    ]


def build_acl(dep: Deployment, identity: str = "usernames") -> dict:
    """The router's `access_control` section. `identity` is "usernames" or "cert_common_names".

    Ingress rules say what a subject may send into the router (puts, declarations); egress rules
    say what the router may deliver to it. Both are needed: a denied egress stops a subscriber
    from receiving keys it managed to declare through a wider expression.
    """
    if identity not in ("usernames", "cert_common_names"):
        raise ValueError(f"identity must be usernames or cert_common_names, not {identity!r}")
    rules: list[dict] = []
    subjects: list[dict] = []
    policies: list[dict] = []

    def grant(user: str, user_rules: list[dict]) -> None:
        if user != dep.recorder_user:
            # A client's declared publisher sends only once the router has told it of a matching
            # subscriber, so publishers must hear of subscriptions (`hnrn/**`: the recorder's and
            # the world's wildcards are supersets of any one key, which a narrower rule would not
            # match). This says who listens, never lets anyone send: puts stay checked on ingress.
            user_rules = [*user_rules, _rule(f"{user}:hear-subscribers", "egress", SUB, ["hnrn/**", ANY_ADV])]
        subjects.append({"id": f"subject:{user}", identity: [user]})
        rules.extend(user_rules)
        policies.append({"id": f"policy:{user}", "rules": [r["id"] for r in user_rules], "subjects": [f"subject:{user}"]})

    ws = dep.worlds
    world_pub = [f"hnrn/{w}/*/{k}" for w in ws for k in WORLD_ROBOT_KEYS] + [f"hnrn/{w}/{k}" for w in ws for k in WORLD_KEYS]
    cmd_keys = [f"hnrn/{w}/*/cmd_vel" for w in ws]
    live_keys = [f"hnrn/{w}/*/{ALIVE}" for w in ws]
    consumed_keys = [f"hnrn/{w}/{CONSUMED_KEY}" for w in ws]
    grant(dep.world_user, [
        _rule("world:publish", "ingress", PUT, world_pub),
        _rule("world:subscribe", "ingress", SUB + LIVE_SUB, cmd_keys + live_keys + consumed_keys),
        _rule("world:receive", "egress", PUT, cmd_keys + consumed_keys),
        _rule("world:liveliness", "egress", TOKEN + ["reply"], live_keys),
        *_recorded(dep.world_user, world_pub),
    ])
    actor_keys = [f"hnrn/{w}/{LEARNER_KEY}" for w in ws]
    exp_keys = [f"hnrn/{w}/*/experience" for w in ws]
    grant(dep.learner_user, [
        _rule("learner:publish", "ingress", PUT, actor_keys + consumed_keys),
        _rule("learner:token", "ingress", TOKEN, [f"hnrn/{w}/learner/{ALIVE}" for w in ws]),
        _rule("learner:subscribe", "ingress", SUB, exp_keys),
        _rule("learner:receive", "egress", PUT, exp_keys),
        *_recorded(dep.learner_user, actor_keys + consumed_keys),
    ])
    grant(dep.recorder_user, [
        _rule("recorder:token", "ingress", TOKEN, [f"hnrn/{w}/recorder/{ALIVE}" for w in ws]),
        _rule("recorder:subscribe", "ingress", SUB + LIVE_SUB, ["hnrn/**"]),
        _rule("recorder:receive", "egress", PUT + TOKEN + ["reply"], ["hnrn/**"]),
        # history and recovery: ask the publishers' caches, hear their tokens and heartbeats
        _rule("recorder:adv-ask", "ingress", ["query", *SUB, *LIVE_SUB], [ANY_ADV]),
        _rule("recorder:adv-hear", "egress", PUT + TOKEN + ["reply"], [ANY_ADV]),
    ])
    for w in ws:
        for r in dep.robots:
            user = dep.agent_user(w, r)
            own_in = [f"hnrn/{w}/{r}/{k}" for k in AGENT_SUBSCRIBES] + [f"hnrn/{w}/clock", f"hnrn/{w}/{LEARNER_KEY}"]
            own_out = [f"hnrn/{w}/{r}/{k}" for k in AGENT_PUBLISHES]
            grant(user, [
                _rule(f"{user}:publish", "ingress", PUT, own_out),
                _rule(f"{user}:token", "ingress", TOKEN, [f"hnrn/{w}/{r}/{ALIVE}"]),
                _rule(f"{user}:subscribe", "ingress", SUB, own_in),
                _rule(f"{user}:receive", "egress", PUT, own_in),
                *_recorded(user, own_out),
            ])
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}
