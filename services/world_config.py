"""A world service's configuration: what it runs, how it keeps time, what it publishes when,
and the checks of all of it before any session is opened (`check_config`)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field

from hnrn_core.config import WorldConfig
from hnrn_core.errors import UserError
from hnrn_core.scenarios import make_scenario
from hnrn_core.scenarios.cycle import parse_cycle
from services.pacing import DEFAULT_LEAD_STEPS, MIN_LEAD_STEPS
from services.transport import RECORDED_CACHE_SAMPLES, ZenohConfig, check_zenoh_config

BACKENDS = ("fast", "pybullet")
@dataclass
class WorldServiceConfig:
    world: str = "w0"
    """The <world> segment of every key."""
    scenario: str = "circle-4"
    """A registry scenario, or a comma-separated cycle of them (one per episode in turn, the
    world as large as the largest: hnrn_core/scenarios/cycle.py)."""
    seed: int = 0
    """Episode e uses scenario seed `seed + e` (one seed derives everything)."""
    mode: str = "lockstep"
    episodes: int = 1
    """Episodes to run; 0 runs until stopped (training)."""
    max_steps: int | None = None
    """Step cap per episode; default the evaluation cap (60 s)."""
    period_s: float = 0.1
    """Realtime tick."""
    stale_s: float = 0.3
    """Realtime watchdog: a command older than this stops the robot."""
    lockstep_timeout_s: float = 2.0
    """Lockstep: step anyway after this long; robots without a command stand still."""
    startup_timeout_s: float = 60.0
    """How long to wait for every agent (and `wait_for`) before step 0."""
    wait_for: list[str] = field(default_factory=list)
    """Other liveliness tokens to wait for before step 0, e.g. ["recorder"]."""
    start_without_missing: bool = False
    """At `startup_timeout_s`, start with the agents that are live (at least one; `wait_for` all):
    the missing ones' robots are lost from step 0 and rejoin when their agent comes (the launcher's
    default: one agent that cannot start must not stop the fleet)."""
    backend: str = "fast"
    scene_every: int = 5
    """Steps between SceneUpdates (robots); targets/obstacles go with the first, every 50th and the last."""
    goal_every: int = 10
    """Steps between goal (PoseInFrame) messages; the agents get their target in `state` every step."""
    stop_when_done: bool = True
    """End an episode once every robot is done; False runs to the cap (benchmarks: a fixed step count)."""
    result_file: str | None = None
    """Write the final metrics and timing figures here (JSON) when done."""
    pace_by_learner: bool = False
    """Lockstep, training: publish a step only while at most `max_lead_steps` ahead of the last
    step the learner's trainer took (`hnrn/<world>/learner/consumed`, services/pacing.py), so the
    fleet feeds the trainer at its own pace; the learner's token gone while waiting ends the run."""
    max_lead_steps: int = DEFAULT_LEAD_STEPS
    """How far a paced world may run ahead of its learner, in steps (at least MIN_LEAD_STEPS)."""
    cache_samples: int = RECORDED_CACHE_SAMPLES
    """Samples per key each publisher keeps for a recorder to recover (5 s at 10 Hz)."""
    zenoh: ZenohConfig = field(default_factory=ZenohConfig)


def make_world(backend: str, scenario, config: WorldConfig | None = None):
    if backend == "fast":
        from hnrn_core.world import World

        return World(scenario, config)
    if backend == "pybullet":
        try:
            from hnrn_core.pybullet_world import PyBulletWorld
        except ImportError as exc:
            raise UserError(f"backend pybullet is not available ({exc}): use --backend fast") from None
        return PyBulletWorld(scenario, config)
    raise UserError(f"unknown backend {backend!r}: use one of {', '.join(BACKENDS)}")


def tick_topics(cfg: WorldServiceConfig, step: int, final: bool) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """What a recorded world publishes at a step: (per-robot topics, world topics), events aside.
    The one place that says it (the soak bench derives its expected messages from it)."""
    robot = ("state", "scan", "pose") + (("goal",) if step % cfg.goal_every == 0 or final else ())
    world = ("clock",) + (("scene",) if step % cfg.scene_every == 0 or final else ())
    return robot, world


def check_config(config: WorldServiceConfig) -> None:
    """Everything that can be wrong with a world's config, before any session is opened."""
    check_zenoh_config(config.zenoh)
    if config.mode not in ("lockstep", "realtime"):
        raise UserError(f"unknown mode {config.mode!r}: use lockstep or realtime")
    if config.backend not in BACKENDS:
        raise UserError(f"unknown backend {config.backend!r}: use one of {', '.join(BACKENDS)}")
    for name in ("seed", "episodes"):
        if getattr(config, name) < 0:
            raise UserError(f"--{name.replace('_', '-')} must be >= 0, got {getattr(config, name)}")
    if config.max_steps is not None and config.max_steps < 1:
        raise UserError(f"--max-steps must be >= 1, got {config.max_steps}")
    for name in ("period_s", "stale_s", "lockstep_timeout_s", "startup_timeout_s"):
        if not getattr(config, name) > 0:
            raise UserError(f"{name} must be positive, got {getattr(config, name)}")
    for name in ("scene_every", "goal_every", "cache_samples"):
        if getattr(config, name) < 1:
            raise UserError(f"{name} must be >= 1, got {getattr(config, name)}")
    if config.pace_by_learner:
        if config.mode != "lockstep":
            raise UserError("--pace-by-learner paces a lockstep world (a realtime one keeps its tick)")
        if "learner" not in config.wait_for:
            raise UserError("--pace-by-learner needs --wait-for learner (the world must see the learner it waits for)")
        if config.max_lead_steps < MIN_LEAD_STEPS:
            raise UserError(f"--max-lead-steps must be >= {MIN_LEAD_STEPS} (the learner takes a step once rows two "
                            f"steps later came, and an episode's step 0 has none), got {config.max_lead_steps}")
    for layout in parse_cycle(config.scenario):
        if make_scenario(layout, config.seed).n_robots < 1:
            raise UserError(f"scenario {layout} has no robots: pass e.g. circle-4")
    if config.result_file:
        parent = os.path.dirname(os.path.abspath(config.result_file))
        if not os.path.isdir(parent):
            raise UserError(f"--result {config.result_file}: directory {parent} does not exist")
