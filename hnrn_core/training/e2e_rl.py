"""The e2e-rl baseline's training loop (`hnrn train e2e-rl`): PPO on the hybrid reward, robots
of several worlds stepped side by side (hnrn_core.world.World, the one way to step), every
robot of every world acting with the one shared policy (N transitions per world step).

Training worlds are drawn from a mix of circle-N and random-N layouts (seeds from 10^7 up, so
they never coincide with evaluation seeds); an episode ends when every robot is done or at the
training cap. A robot that arrived or collided stops and stays an obstacle, as in evaluation.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from hnrn_core.metrics import aggregate
from hnrn_core.policies.base import to_cmd_vel
from hnrn_core.policies.e2e_rl import WEIGHTS_DIR, WEIGHTS_FILE, E2EInput, E2EInputConfig, E2EPolicy, save_weights
from hnrn_core.rollout import observe, run_episode
from hnrn_core.scenarios import make_scenario
from hnrn_core.training.hybrid_reward import HybridReward, goal_distance
from hnrn_core.training.ppo import PPO, PPOConfig, gae
from hnrn_core.training.logs import LOG_COLUMNS as FIG4_COLUMNS, CsvLog, command_line, plot_curves, read_csv, record_manifest
from hnrn_core.world import World

TRAIN_SEED_BASE = 10_000_000
"""Training layouts use seeds from here on; evaluation uses small seeds."""
EVAL_SEED_BASE = 900_000
"""Periodic evaluation during training: fixed layouts, apart from the table's seeds."""

LOG_COLUMNS = FIG4_COLUMNS + ["iteration", "env_rows", "entropy", "approx_kl", "train_robot_success", "train_collision_rate",
                              "eval_robot_success", "eval_collision_rate"]


@dataclass
class E2ETrainConfig:
    seed: int = 0
    """Seeds torch, the sampler and the training layouts."""
    iterations: int = 600
    """PPO iterations (one batch of roll-out rows, then `epochs` passes of minibatch updates)."""
    rows_per_iteration: int = 8192
    """Robot-steps collected per iteration."""
    worlds: int = 4
    """Worlds stepped side by side (their robots share one policy call)."""
    scenarios: tuple[str, ...] = ("circle-2", "circle-4", "circle-8", "circle-12", "circle-16", "random-4", "random-12", "random-20",
                                  "random-32")
    """Training layouts, drawn uniformly per episode."""
    episode_cap: int = 400
    """Training step cap (40 s): long enough for a 10 m crossing with detours."""
    max_wall_s: float = 0.0
    """Stop (checkpoint and export) after this much training wall time; 0 = no limit."""
    eval_scenario: str = "random-20"
    """Scenario of the periodic evaluation."""
    eval_every: int = 10
    """Iterations between periodic evaluations."""
    eval_episodes: int = 5
    """Episodes per periodic evaluation."""
    checkpoint_every: int = 10
    """Iterations between checkpoints."""
    run_dir: str = "runs/e2e-rl"
    """Where log.csv, curves.png and checkpoint.pt go."""
    weights_out: str = str(WEIGHTS_DIR / WEIGHTS_FILE)
    """Exported numpy weights ('' = do not export)."""
    ppo: PPOConfig = field(default_factory=PPOConfig)
    input: E2EInputConfig = field(default_factory=E2EInputConfig)
    reward: HybridReward = field(default_factory=HybridReward)


class _Slot:
    """One world in the roll-out with its robots' input history and bookkeeping."""

    def __init__(self, world: World, input_config: E2EInputConfig):
        self.world = world
        self.input = E2EInput(input_config, world.n_robots)
        self.features = self.input(observe(world))
        self.distance = goal_distance(world.state)
        self.last_row = np.full(world.n_robots, -1, dtype=np.int64)
        self.steps = 0


class E2ETrainer:
    def __init__(self, config: E2ETrainConfig):
        self.cfg = config
        self.ppo = PPO(config.input.dim, 2, config.ppo, seed=config.seed)
        self.rng = np.random.default_rng(config.seed)
        self.episode_count = 0
        self.iteration = 0
        self.env_rows = 0
        self.wall_offset_s = 0.0
        self.slots = [self._new_slot() for _ in range(config.worlds)]
        self._ep_stats: list[tuple[float, float]] = []
        self.commands: list[str] = []
        """Every command line that trained this run (a resumed run lists each session)."""

    def _new_slot(self) -> _Slot:
        name = self.cfg.scenarios[int(self.rng.integers(len(self.cfg.scenarios)))]
        seed = TRAIN_SEED_BASE + self.cfg.seed * 100_000 + self.episode_count
        self.episode_count += 1
        return _Slot(World(make_scenario(name, seed)), self.cfg.input)

    def collect(self) -> dict:
        """One batch of >= rows_per_iteration rows with GAE advantages."""
        cfg = self.cfg
        obs, act, logp, val, rew, term, nxt, nval = [], [], [], [], [], [], [], []
        n_rows = 0
        for s in self.slots:
            s.last_row[:] = -1
        pending: list[tuple[int, _Slot, int]] = []  # (row, slot, robot) cut by the batch end
        while n_rows < cfg.rows_per_iteration:
            active = [np.flatnonzero(~s.world.state.done) for s in self.slots]
            x = np.concatenate([s.features[a] for s, a in zip(self.slots, active)])
            a_all, lp_all, v_all = self.ppo.act(x)
            k = 0
            for si, (s, idx) in enumerate(zip(self.slots, active)):
                m = len(idx)
                rows = np.arange(n_rows + k, n_rows + k + m)
                a = a_all[k:k + m]
                k += m
                for r_i, robot in zip(rows, idx):
                    if s.last_row[robot] >= 0:
                        nxt[s.last_row[robot]] = int(r_i)
                cmd = np.zeros((s.world.n_robots, 2))
                cmd[idx] = to_cmd_vel(a, s.world.config)
                ev = s.world.step(cmd)
                s.steps += 1
                st = s.world.state
                dist = goal_distance(st)
                arrived = np.isin(idx, ev.arrived)
                collided = np.isin(idx, ev.collided)
                r = cfg.reward(s.distance[idx], dist[idx], arrived, collided, cmd[idx, 1])
                s.distance = dist
                s.features = s.input(observe(s.world))
                obs.append(x[k - m:k])
                act.append(a)
                logp.append(lp_all[k - m:k])
                val.append(v_all[k - m:k])
                rew.append(r)
                ended = arrived | collided
                term.append(ended)
                nxt.extend([-1] * m)
                nval.append(np.zeros(m))
                s.last_row[idx] = np.where(ended, -1, rows)
                if s.world.all_done or s.steps >= cfg.episode_cap:
                    open_robots = np.flatnonzero(s.last_row >= 0)
                    if open_robots.size:
                        nval[-1][np.isin(idx, open_robots)] = self.ppo.value(s.features[open_robots])
                    self._ep_stats.append((float(st.arrived.mean()), float(st.collided.mean())))
                    self.slots[si] = self._new_slot()
            n_rows += k
        for s in self.slots:
            for robot in np.flatnonzero(s.last_row >= 0):
                pending.append((int(s.last_row[robot]), s, int(robot)))
        nval_flat = np.concatenate(nval)
        if pending:
            feats = np.stack([s.features[robot] for _, s, robot in pending])
            nval_flat[[row for row, _, _ in pending]] = self.ppo.value(feats)
        rew_flat = np.concatenate(rew)
        val_flat = np.concatenate(val)
        adv, ret = gae(rew_flat, val_flat, nval_flat, np.concatenate(term), np.array(nxt), cfg.ppo.gamma, cfg.ppo.gae_lambda)
        return {"obs": np.concatenate(obs), "actions": np.concatenate(act), "log_probs": np.concatenate(logp),
                "advantages": adv, "returns": ret, "reward": float(rew_flat.mean()), "rows": len(rew_flat)}

    def policy(self) -> E2EPolicy:
        return E2EPolicy(self.ppo.actor_params(), self.cfg.input)

    def evaluate(self) -> dict:
        pol = self.policy()
        eps = [run_episode(World(make_scenario(self.cfg.eval_scenario, EVAL_SEED_BASE + i)), pol, seed=i).metrics
               for i in range(self.cfg.eval_episodes)]
        return aggregate(eps)

    # -- checkpoints ---------------------------------------------------------------------
    def save_checkpoint(self, path: Path) -> None:
        import torch

        tmp = path.with_suffix(".tmp")
        torch.save({"ppo": self.ppo.state_dict(), "iteration": self.iteration, "episode_count": self.episode_count,
                    "env_rows": self.env_rows, "wall_s": self.wall_offset_s, "rng": self.rng.bit_generator.state, "config": asdict(self.cfg),
                    "commands": self.commands}, tmp)
        tmp.replace(path)

    def load_checkpoint(self, path: Path) -> None:
        import torch

        state = torch.load(path, weights_only=False)
        self.ppo.load_state_dict(state["ppo"])
        self.iteration = int(state["iteration"])
        self.episode_count = int(state["episode_count"])
        self.env_rows = int(state.get("env_rows", 0))
        self.wall_offset_s = float(state["wall_s"])
        self.rng.bit_generator.state = state["rng"]
        if "commands" in state:
            self.commands = list(state["commands"])
        else:  # checkpoints written before sessions were recorded: an equivalent command from the saved config
            self.commands = [f"{config_command(state['config'])}  (reconstructed from the checkpoint's config; up to iteration "
                             f"{self.iteration})"]
        self.slots = [self._new_slot() for _ in range(self.cfg.worlds)]

    def total_env_rows(self) -> int:
        """Robot-steps over all sessions, from the log (one row per iteration; the last row of an
        iteration wins if a resumed run repeated it); the counter if there is no log."""
        log = Path(self.cfg.run_dir) / "log.csv"
        if not log.exists():
            return self.env_rows
        cols = read_csv(log)
        per_iteration = {int(i): int(r) for i, r in zip(cols["iteration"], cols["env_rows"]) if i <= self.iteration}
        return sum(per_iteration.values())

    def export(self, path, wall_s: float) -> dict:
        self.env_rows = self.total_env_rows()
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = {"command": command_line(), "seed": self.cfg.seed, "iterations": self.iteration, "updates": self.ppo.updates,
                "sessions": self.commands, "env_rows": self.env_rows}
        save_weights(path, self.ppo.actor_params(), self.cfg.input, meta)
        extra = {"method": "e2e-rl", "iterations": self.iteration, "updates": self.ppo.updates, "sessions": self.commands,
                 "env_rows": self.env_rows}
        record_manifest(path.parent, [path.name], self.cfg.seed, wall_s, extra, command=meta["command"])
        return {"path": str(path), **meta, "wall_s": round(wall_s, 1)}


def config_command(cfg: dict) -> str:
    """The `hnrn train e2e-rl` command line that gives this config (as saved in a checkpoint)."""
    ppo = cfg["ppo"]
    flags = {"--seed": cfg["seed"], "--iterations": cfg["iterations"], "--rows": cfg["rows_per_iteration"],
             "--worlds": cfg["worlds"], "--scenarios": ",".join(cfg["scenarios"]), "--episode-cap": cfg["episode_cap"],
             "--lr": ppo["lr"], "--epochs": ppo["epochs"], "--minibatch": ppo["minibatch"], "--eval-every": cfg["eval_every"],
             "--eval-episodes": cfg["eval_episodes"], "--checkpoint-every": cfg["checkpoint_every"], "--run-dir": cfg["run_dir"]}
    return "hnrn train e2e-rl " + " ".join(f"{k} {v}" for k, v in flags.items())


def train_e2e_rl(cfg: E2ETrainConfig, resume: bool = False, progress: bool = True) -> dict:
    """Run (or resume) training; writes run_dir/{log.csv, curves.png, checkpoint.pt} and the weights."""
    import torch
    from tqdm import tqdm

    torch.set_num_threads(1)
    run_dir = Path(cfg.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    ckpt = run_dir / "checkpoint.pt"
    trainer = E2ETrainer(cfg)
    if resume and ckpt.exists():
        trainer.load_checkpoint(ckpt)
    log = CsvLog(run_dir / "log.csv", LOG_COLUMNS, resume=resume and trainer.iteration > 0)
    trainer.commands.append(command_line())
    t0 = time.monotonic() - trainer.wall_offset_s
    bar = tqdm(total=cfg.iterations, initial=trainer.iteration, desc="e2e-rl PPO", unit="it", disable=not progress)
    last = {}
    try:
        while trainer.iteration < cfg.iterations and not (cfg.max_wall_s and trainer.wall_offset_s >= cfg.max_wall_s):
            batch = trainer.collect()
            stats = trainer.ppo.update(batch["obs"], batch["actions"], batch["log_probs"], batch["advantages"], batch["returns"])
            trainer.iteration += 1
            trainer.env_rows += batch["rows"]
            eps, trainer._ep_stats = trainer._ep_stats, []
            row = {"update": trainer.ppo.updates, "iteration": trainer.iteration, "env_rows": batch["rows"],
                   "reward": batch["reward"], **stats,
                   "train_robot_success": float(np.mean([e[0] for e in eps])) if eps else float("nan"),
                   "train_collision_rate": float(np.mean([e[1] for e in eps])) if eps else float("nan")}
            if trainer.iteration % cfg.eval_every == 0 or trainer.iteration == cfg.iterations:
                ev = trainer.evaluate()
                row.update(eval_success_rate=ev["success_rate"], eval_robot_success=ev["robot_success_rate"],
                           eval_collision_rate=ev["collision_rate"])
            row["wall_s"] = time.monotonic() - t0
            trainer.wall_offset_s = row["wall_s"]
            log.write(**row)
            last = row
            bar.update(1)
            bar.set_postfix(R=f"{row['reward']:.3f}", arr=f"{row['train_robot_success']:.2f}",
                            col=f"{row['train_collision_rate']:.2f}", ev=f"{row.get('eval_success_rate', float('nan')):.2f}")
            if trainer.iteration % cfg.checkpoint_every == 0:
                trainer.save_checkpoint(ckpt)
                plot_curves(run_dir / "log.csv", run_dir / "curves.png", "e2e-rl (PPO, hybrid reward)")
    finally:
        bar.close()
    trainer.save_checkpoint(ckpt)
    plot_curves(run_dir / "log.csv", run_dir / "curves.png", "e2e-rl (PPO, hybrid reward)")
    entry = trainer.export(cfg.weights_out, trainer.wall_offset_s) if cfg.weights_out else {}
    return {"last": last, "weights": entry, "run_dir": str(run_dir)}
