"""The key grammar of the distributed system, and the one error every decoder raises.

    hnrn/<world>/<robot>/{scan,pose,goal,state,cmd_vel,experience,diagnostics,alive}
    hnrn/<world>/{clock,events,scene}
    hnrn/<world>/learner/{actor,consumed}

World and robot names are single key segments (no / and none of Zenoh's wildcard or
reserved characters), so a key always splits back into (world, robot, topic).
"""

from __future__ import annotations

ROBOT_TOPICS = ("scan", "pose", "goal", "state", "cmd_vel", "experience", "diagnostics")
WORLD_TOPICS = ("clock", "events", "scene")


class DecodeError(ValueError):
    """A payload or key that must not be applied; `reason` is a short kind for counting
    (the kinds of `services.input_guard`: truncated, schema, size, nonfinite, range,
    unknown_robot, wrong_key, oversize)."""

    def __init__(self, reason: str, detail: str, key: str = ""):
        self.reason = reason
        self.detail = detail
        self.key = key
        super().__init__(f"{key + ': ' if key else ''}{reason}: {detail}")


def robot_name(index: int) -> str:
    return f"robot{int(index)}"


def robot_index(name: str) -> int:
    """Index of `robotK`; raises DecodeError("unknown_robot") for anything else."""
    if not name.startswith("robot") or not name[5:].isdigit() or (len(name) > 6 and name[5] == "0"):
        raise DecodeError("unknown_robot", f"{name!r} is not a robot id (robot0, robot1, ...)")
    return int(name[5:])


def _check_name(kind: str, name: str) -> str:
    if not name or any(c in name for c in "/*$?#"):
        raise ValueError(f"{kind} name {name!r} must be non-empty without / * $ ? #")
    return name


def robot_key(world: str, robot: str, topic: str) -> str:
    if topic not in ROBOT_TOPICS and topic != "alive":
        raise ValueError(f"unknown robot topic {topic!r}")
    return f"hnrn/{_check_name('world', world)}/{_check_name('robot', robot)}/{topic}"


def world_key(world: str, topic: str) -> str:
    if topic not in WORLD_TOPICS:
        raise ValueError(f"unknown world topic {topic!r}")
    return f"hnrn/{_check_name('world', world)}/{topic}"


def actor_key(world: str) -> str:
    return f"hnrn/{_check_name('world', world)}/learner/actor"


def consumed_key(world: str) -> str:
    """Where the learner says which step of `world` its trainer took last (`services.pacing`)."""
    return f"hnrn/{_check_name('world', world)}/learner/consumed"


def alive_key(world: str, who: str) -> str:
    """Liveliness token key: `who` is a robot id (agents) or `recorder` / `learner`."""
    return f"hnrn/{_check_name('world', world)}/{_check_name('role', who)}/alive"


def parse_key(key: str) -> tuple[str, str | None, str]:
    """`hnrn/w/robot3/scan` -> ("w", "robot3", "scan"); `hnrn/w/clock` -> ("w", None, "clock")."""
    parts = str(key).split("/")
    if len(parts) == 3 and parts[0] == "hnrn":
        return parts[1], None, parts[2]
    if len(parts) == 4 and parts[0] == "hnrn":
        return parts[1], parts[2], parts[3]
    raise DecodeError("wrong_key", f"{key!r} is not an hnrn key")
