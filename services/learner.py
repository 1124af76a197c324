"""The learner service: one replay buffer and one DDPG for every agent of every world.

Experience arrives on `hnrn/*/*/experience` (several worlds scale training out: each adds its
agents' transitions), is checked and added to `hnrn_core.training.ddpg.DDPG`; updates run at
`updates_per_transition` gradient steps per received transition; the actor is published every
`publish_every_s` on `hnrn/<world>/learner/actor` of every world seen, with a version that only
rises (it is saved in the checkpoint, so a restarted learner resumes from its last checkpoint and
keeps counting up) and the canonical sha256 the agents check before swapping.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import queue
import sys
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hnrn_core.errors import UserError
from services import messages as msg
from services.input_guard import InputGuard
from services.transport import (ZenohConfig, check_zenoh_config, declare_recorded_publisher, open_session,
                                stop_on_signals)


@dataclass
class LearnerConfig:
    worlds: str = "*"
    """Comma-separated worlds to learn from, or * for all."""
    checkpoint_dir: str | None = None
    """learner.pt (DDPG + version) is saved here every `checkpoint_every_s` and loaded at start."""
    checkpoint_every_s: float = 10.0
    publish_every_s: float = 1.0
    updates_per_transition: float = 1.0
    learning_starts: int = 2000
    """Transitions gathered before the first update."""
    max_updates_per_round: int = 16
    """Between two inbox drains: keeps the learner responsive while it trains."""
    seed: int = 0
    init_actor: str | None = None
    """An actor npz to start from (ignored when a checkpoint exists)."""
    variant: str | None = None
    """The actor trained, as `hnrn train ddpg --variant` names it: 'memory' (the shipped `hnrn`
    actor) or 'hnrn' (the paper's scan-only one). It sets the experience's input size. None:
    the variant of `init_actor` (by its input size), else memory."""
    obs_dim: int | None = None
    """Actor input size; default the variant's (`ddpg_loop.actor_dim`)."""
    max_updates: int = 0
    """Stop after this many updates (0 = until stopped)."""
    log_csv: str | None = None
    result_file: str | None = None
    zenoh: ZenohConfig = field(default_factory=ZenohConfig)


def resolve_variant(cfg: LearnerConfig) -> str:
    """The variant a learner trains: its own, else its initial actor's, else memory."""
    if cfg.variant is not None:
        return cfg.variant
    if cfg.init_actor and os.path.isfile(cfg.init_actor):
        from hnrn_core.policies.numpy_actor import NumpyActor
        from hnrn_core.training.transitions import actor_variant

        try:
            return actor_variant(NumpyActor.from_npz(cfg.init_actor).input_dim)
        except ValueError as exc:
            raise UserError(f"--init-actor {cfg.init_actor}: {exc}") from None
    return "memory"


def _load_actor_into(ddpg, path: str) -> None:
    import torch

    from hnrn_core.errors import MissingWeights

    if not os.path.isfile(path):
        raise MissingWeights(f"--init-actor {path} not found: pass an actor .npz (`hnrn train ddpg` writes one)")
    with np.load(path) as data:
        params = {k: data[k] for k in data.files}
    linears = [m for m in ddpg.actor.net if isinstance(m, torch.nn.Linear)]
    with torch.no_grad():
        for i, lin in enumerate(linears):
            lin.weight.copy_(torch.as_tensor(params[f"w{i}"]))
            lin.bias.copy_(torch.as_tensor(params[f"b{i}"]))
    ddpg.actor_target.load_state_dict(ddpg.actor.state_dict())


class Learner:
    def __init__(self, cfg: LearnerConfig, session, stop):
        import torch

        from hnrn_core.training.ddpg_loop import TrainConfig, actor_dim
        from hnrn_core.training.ddpg import DDPG

        torch.set_num_threads(1)  # two cores shared by every process of the run
        self.cfg = cfg
        self.session = session
        self.stop = stop
        self.variant = resolve_variant(cfg)
        self.obs_dim = cfg.obs_dim or actor_dim(self.variant)
        # The same DDPG hyper-parameters as the in-process trainer; the layers of the actor it
        # continues from.
        ddpg_cfg = TrainConfig().ddpg
        if cfg.init_actor and os.path.isfile(cfg.init_actor):
            with np.load(cfg.init_actor) as data:
                ws = sorted((k for k in data.files if k.startswith("w")), key=lambda k: int(k[1:]))
                shapes = [data[k].shape for k in ws]
            if shapes[0][1] != self.obs_dim:
                raise UserError(f"--init-actor {cfg.init_actor} takes {shapes[0][1]} inputs, variant {self.variant} "
                                f"{self.obs_dim}: pass the matching --variant")
            ddpg_cfg = dataclasses.replace(ddpg_cfg, hidden=tuple(int(s[0]) for s in shapes[:-1]))
        self.ddpg = DDPG(self.obs_dim, 2, ddpg_cfg, seed=cfg.seed)
        self.version = 0
        self.rows = 0
        self.ckpt = Path(cfg.checkpoint_dir) / "learner.pt" if cfg.checkpoint_dir else None
        if self.ckpt is not None and self.ckpt.exists():
            extra = self.ddpg.load(self.ckpt)
            self.version = int(extra.get("version", 0))
            self.rows = int(extra.get("rows", 0))
            print(f"learner: resumed {self.ckpt} at version {self.version}, {self.ddpg.updates} updates", file=sys.stderr, flush=True)
        elif cfg.init_actor:
            _load_actor_into(self.ddpg, cfg.init_actor)
        # Every published version is also noted on its own (a few bytes a publication): a learner
        # killed between two checkpoints must not come back publishing versions the agents have
        # already run, since they reject anything not newer (services/weights_verify.py).
        self.version_file = Path(cfg.checkpoint_dir) / "version.json" if cfg.checkpoint_dir else None
        if self.version_file is not None and self.version_file.exists():
            try:
                self.version = max(self.version, int(json.loads(self.version_file.read_text())["version"]))
            except (ValueError, KeyError, TypeError):
                pass
        self.inbox: queue.SimpleQueue = queue.SimpleQueue()
        self.guard = InputGuard("learner")
        self.worlds_seen: set[str] = set()
        self.pubs = {}
        self.budget = 0.0
        self.rewards: deque = deque(maxlen=5000)
        self.successes: deque = deque(maxlen=20)
        self.episodes_seen = 0
        self.rows_at_start = self.rows
        self.updates_at_start = self.ddpg.updates
        self.published = 0
        self.t0 = time.monotonic()
        self.first_row_t: float | None = None
        self.last_row_t: float | None = None
        self.first_update_t: float | None = None  # the start of the first round of updates
        self.last_update_t: float | None = None  # the end of the last
        self.last_loss = {"actor_loss": float("nan"), "critic_loss": float("nan")}
        keys = ["hnrn/*/*/experience"] if cfg.worlds == "*" else [f"hnrn/{w.strip()}/*/experience" for w in cfg.worlds.split(",")]
        self.subs = [session.declare_subscriber(k, self._on_experience) for k in keys]
        self.subs.append(session.declare_subscriber("hnrn/*/events", self._on_event))
        self.tokens = {}  # hnrn/<world>/learner/alive, one per world served (declared on first sight for *)
        if cfg.worlds != "*":
            for w in cfg.worlds.split(","):
                self._serve(w.strip())

    def _on_experience(self, sample) -> None:
        key = str(sample.key_expr)
        try:
            e = msg.decode_experience(sample.payload.to_bytes(), key, obs_dim=self.obs_dim)
        except msg.DecodeError as exc:
            self.guard.reject(exc.reason, key, exc.detail)
            return
        self.guard.ok()
        self.inbox.put(("exp", key.split("/")[1], e))

    def _on_event(self, sample) -> None:
        key = str(sample.key_expr)
        try:
            e = msg.decode_event(sample.payload.to_bytes(), key)
        except msg.DecodeError as exc:
            self.guard.reject(exc.reason, key, exc.detail)
            return
        if e.kind == "episode_end":
            self.inbox.put(("end", str(sample.key_expr).split("/")[1], e))

    def _serve(self, world: str) -> None:
        if world not in self.tokens:
            self.tokens[world] = self.session.liveliness().declare_token(msg.alive_key(world, "learner"))
        self.worlds_seen.add(world)

    def _publisher(self, world: str):
        import zenoh

        pub = self.pubs.get(world)
        if pub is None:
            # Recorded, so sequenced like every recorded stream (the recorder's AdvancedSubscriber
            # would order unsequenced samples by router timestamp and drop "late" ones); the
            # weights are megabytes: the cache holds the latest version only.
            pub = self.pubs[world] = declare_recorded_publisher(
                self.session, msg.actor_key(world), zenoh.Encoding(msg.MESSAGE_TYPES["actor"].zenoh_encoding),
                zenoh.CongestionControl.BLOCK, cache_samples=1)
        return pub

    def drain(self) -> int:
        n = 0
        while True:
            try:
                kind, world, item = self.inbox.get_nowait()
            except queue.Empty:
                return n
            if kind == "end":
                # decode_event checked that the detail and its metrics are JSON objects
                self.episodes_seen += 1
                self.successes.append(item.detail.get("metrics", {}).get("success") is True)
                continue
            self._serve(world)
            self.ddpg.add(item.transition())
            self.rows += item.rows
            self.rewards.extend(item.reward.tolist())
            self.budget += item.rows * self.cfg.updates_per_transition
            self.last_row_t = time.monotonic()
            self.first_row_t = self.first_row_t or self.last_row_t
            n += item.rows

    def train(self) -> int:
        if not self.ddpg.ready or len(self.ddpg.buffer) < self.cfg.learning_starts:
            self.budget = 0.0
            return 0
        n = min(int(self.budget), self.cfg.max_updates_per_round)
        if n <= 0:
            return 0
        self.first_update_t = self.first_update_t or time.monotonic()
        self.last_loss = self.ddpg.update(n)
        self.budget -= n
        self.last_update_t = time.monotonic()
        return n

    def publish(self) -> None:
        if not self.worlds_seen:
            return
        self.version += 1
        if self.version_file is not None:
            self.version_file.parent.mkdir(parents=True, exist_ok=True)
            tmp = self.version_file.with_suffix(".tmp")
            tmp.write_text(json.dumps({"version": self.version}))
            os.replace(tmp, self.version_file)
        payload = msg.encode_actor(self.version, self.ddpg.actor_params(), self.ddpg.updates, "learner", time.time_ns())
        for w in sorted(self.worlds_seen):
            self._publisher(w).put(payload)
        self.published += 1

    def checkpoint(self) -> None:
        if self.ckpt is None:
            return
        self.ckpt.parent.mkdir(parents=True, exist_ok=True)
        self.ddpg.save(self.ckpt, extra={"version": self.version, "rows": self.rows})

    def stats(self) -> dict:
        # Rates over the time experience came (first to last row) and updates ran, not over the
        # learner's whole life: a learner on another host starts before the fleet and ends after it.
        span = (self.last_row_t or time.monotonic()) - (self.first_row_t or self.t0)
        upd_span = (self.last_update_t or 0.0) - (self.first_update_t or 0.0)
        updates = self.ddpg.updates - self.updates_at_start
        return {"updates": self.ddpg.updates, "version": self.version, "rows": self.rows,
                "rows_this_run": self.rows - self.rows_at_start,
                "experience_per_s": (self.rows - self.rows_at_start) / span if span > 0 else None,
                "updates_per_s": updates / upd_span if upd_span > 0 else None,
                "published_this_run": self.published,
                "worlds": sorted(self.worlds_seen), "episodes_seen": self.episodes_seen,
                "recent_success_rate": float(np.mean(self.successes)) if self.successes else None,
                "rejected": self.guard.snapshot()["rejected"], **self.last_loss}

    def run(self) -> None:
        cfg = self.cfg
        last_pub = last_ckpt = last_log = time.monotonic()
        writer = None
        log_file = None
        if cfg.log_csv:
            os.makedirs(os.path.dirname(os.path.abspath(cfg.log_csv)), exist_ok=True)
            log_file = open(cfg.log_csv, "a", newline="")
            writer = csv.writer(log_file)
            if log_file.tell() == 0:
                writer.writerow(["update", "wall_s", "actor_loss", "critic_loss", "reward", "eval_success_rate",
                                 "rows", "version", "experience_per_s"])
        try:
            while not self.stop.is_set():
                got = self.drain()
                did = self.train()
                now = time.monotonic()
                if now - last_pub >= cfg.publish_every_s and self.ddpg.updates > 0:
                    self.publish()
                    last_pub = now
                if now - last_ckpt >= cfg.checkpoint_every_s:
                    self.checkpoint()
                    last_ckpt = now
                if writer is not None and now - last_log >= 5.0:
                    s = self.stats()
                    writer.writerow([s["updates"], round(now - self.t0, 2), s["actor_loss"], s["critic_loss"],
                                     float(np.mean(self.rewards)) if self.rewards else "", s["recent_success_rate"],
                                     s["rows"], s["version"], s["experience_per_s"]])
                    log_file.flush()
                    last_log = now
                if cfg.max_updates and self.ddpg.updates >= cfg.max_updates:
                    break
                if not got and not did:
                    time.sleep(0.005)
        finally:
            if self.ddpg.updates > 0:
                self.publish()
            self.checkpoint()
            if log_file is not None:
                log_file.close()


def check_config(config: LearnerConfig) -> None:
    """Everything that can be wrong with a learner's config, before any session is opened."""
    from hnrn_core.errors import MissingWeights

    check_zenoh_config(config.zenoh)
    if not config.worlds or any(not w.strip() or any(c in w for c in "/$?#") for w in config.worlds.split(",")):
        raise UserError(f"--worlds {config.worlds!r}: pass * or comma-separated world names (w0,w1)")
    for name in ("publish_every_s", "checkpoint_every_s"):
        if not getattr(config, name) > 0:
            raise UserError(f"{name} must be positive, got {getattr(config, name)}")
    for name in ("updates_per_transition", "learning_starts", "max_updates", "seed"):
        if getattr(config, name) < 0:
            raise UserError(f"{name} must be >= 0, got {getattr(config, name)}")
    if config.variant not in (None, "memory", "hnrn"):
        raise UserError(f"--variant {config.variant!r}: use memory or hnrn")
    if config.max_updates_per_round < 1:
        raise UserError(f"max_updates_per_round must be >= 1, got {config.max_updates_per_round}")
    if config.init_actor and not os.path.isfile(config.init_actor):
        raise MissingWeights(f"--init-actor {config.init_actor} not found: pass an actor .npz (`hnrn train ddpg` writes one)")
    for what, path in (("--checkpoint-dir", config.checkpoint_dir),):
        if path and os.path.exists(path) and not os.path.isdir(path):
            raise UserError(f"{what} {path} is a file: pass a directory")
    for what, path in (("--log", config.log_csv), ("--result", config.result_file)):
        if path and not os.path.isdir(os.path.dirname(os.path.abspath(path))):
            raise UserError(f"{what} {path}: its directory does not exist")


def main(config: LearnerConfig) -> int:
    check_config(config)
    stop = stop_on_signals()
    with open_session(config.zenoh) as session:
        learner = Learner(config, session, stop)
        learner.run()
        stats = learner.stats()
    if config.result_file:
        Path(config.result_file).write_text(json.dumps(stats))
    print(f"learner: {json.dumps(stats)}", file=sys.stderr, flush=True)
    return 0
