"""DDPG for the collision-avoidance actor, cleanrl style: one config, two nets,
one update function. Table 1 values, with the printed tau/gamma swap fixed."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from hnrn_core.errors import MissingWeights, UserError
from hnrn_core.training.replay import ReplayBuffer
from hnrn_core.training.transitions import Transition


@dataclass
class DDPGConfig:
    actor_lr: float = 1e-4
    """Adam learning rate of the actor (Table 1: 1e-4)."""
    critic_lr: float = 1e-5
    """Adam learning rate of the critic (Table 1: 1e-5)."""
    batch_size: int = 128
    """Rows sampled from the replay buffer per update (Table 1)."""
    gamma: float = 0.99
    """Discount (Table 1's swapped tau: it prints 'tau 0.99, gamma 0.001')."""
    tau: float = 0.001
    """Soft target update rate (the 0.001 that Table 1 prints as gamma)."""
    buffer_size: int = 200_000
    """Replay buffer rows kept; with 20-80 robots stepping at once this is a few minutes of experience."""
    hidden: tuple[int, ...] = (128, 128)
    """Design choice (ours): two hidden ReLU layers of 128: a 60-D scan -> 2 actions is a small
    map, and a small actor keeps the shipped npz ~100 KB and numpy inference ~20 us."""
    grad_clip: float = 10.0
    """Gradient norm clip of the actor's and the critic's updates."""
    action_l2: float = 0.0
    """Weight of mean(a^2) added to the actor loss (0 = plain DDPG). Where the collision-only Q is
    flat (open space: every action is as good) plain DDPG leaves the actor at an arbitrary, often
    saturated action, which eq 9 then adds to the target command; the penalty makes the actor
    answer 0 ('no correction') unless an action actually buys coverage or avoids a crash."""
    anchor_weight: float = 0.0
    """Weight of mean ||mu(s) - mu_anchor(s)||^2 in the actor loss, mu_anchor a frozen copy of the
    actor taken by `set_anchor` (e.g. after imitating a prior): the behaviour-cloning term of
    TD3+BC / DDPGfD. 0 = plain DDPG. Why: a critic that is still learning pulls the actor every
    which way; the anchor keeps it near what is known to work unless Q clearly prefers otherwise."""


def mlp(sizes: list[int], out_act: nn.Module | None) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    if out_act is not None:
        layers.append(out_act)
    return nn.Sequential(*layers)


class Actor(nn.Module):
    """scan features -> tanh (v_x, v_z)."""

    def __init__(self, obs_dim: int, action_dim: int, hidden: tuple[int, ...]):
        super().__init__()
        self.net = mlp([obs_dim, *hidden, action_dim], nn.Tanh())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


class Critic(nn.Module):
    def __init__(self, obs_dim: int, action_dim: int, hidden: tuple[int, ...]):
        super().__init__()
        self.net = mlp([obs_dim + action_dim, *hidden, 1], None)

    def forward(self, x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([x, a], dim=1)).squeeze(1)


def td_target(reward: torch.Tensor, terminated: torch.Tensor, next_q: torch.Tensor, gamma: float) -> torch.Tensor:
    """r + gamma * (1 - terminated) * Q'(s', mu'(s')): a truncated row (cap, arrival) bootstraps,
    a terminated row (collision) does not. `truncated` never enters: it only says 'not terminal'."""
    return reward + gamma * (1.0 - terminated) * next_q


def soft_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    with torch.no_grad():
        for tp, p in zip(target.parameters(), source.parameters()):
            tp.mul_(1.0 - tau).add_(p, alpha=tau)


class DDPG:
    """Networks, optimizers and the replay buffer; `add` rows, `update(n)` gradient steps."""

    def __init__(self, obs_dim: int, action_dim: int = 2, config: DDPGConfig | None = None, seed: int = 0,
                 critic_extra: int = 0):
        """`critic_extra` > 0: an asymmetric actor-critic. Rows then hold obs_dim + critic_extra
        columns; the actor sees the first obs_dim (what a deployed robot has), the critic all of
        them (training-time knowledge such as the target command, which helps it judge what an
        action leads to but is never needed to act)."""
        self.config = config or DDPGConfig()
        self.obs_dim, self.action_dim = int(obs_dim), int(action_dim)
        self.critic_extra = int(critic_extra)
        critic_dim = self.obs_dim + self.critic_extra
        torch.manual_seed(seed)
        self.rng = np.random.default_rng(seed)
        c = self.config
        self.actor = Actor(obs_dim, action_dim, tuple(c.hidden))
        self.critic = Critic(critic_dim, action_dim, tuple(c.hidden))
        self.actor_target = Actor(obs_dim, action_dim, tuple(c.hidden))
        self.critic_target = Critic(critic_dim, action_dim, tuple(c.hidden))
        self.actor_target.load_state_dict(self.actor.state_dict())
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=c.actor_lr)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=c.critic_lr)
        self.buffer = ReplayBuffer(critic_dim, action_dim, c.buffer_size)
        self.updates = 0
        self.anchor: Actor | None = None

    @property
    def ready(self) -> bool:
        return len(self.buffer) >= self.config.batch_size

    def add(self, rows: Transition) -> None:
        self.buffer.add(rows)

    def act(self, obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return self.actor(torch.as_tensor(np.asarray(obs, np.float32))).numpy()

    def update(self, n: int = 1, train_actor: bool = True, anchor_weight: float | None = None) -> dict:
        """n gradient steps; mean losses. Target: r + gamma * (1 - terminated) * Q'(s', mu'(s')):
        a truncated row (cap, arrival) bootstraps, a terminated row (collision) does not.
        `train_actor=False` steps the critic only (the actor and its target stay as they are;
        the actor loss is still reported). `anchor_weight` replaces the config's for these steps."""
        if not self.ready:
            raise UserError(f"DDPG buffer has {len(self.buffer)} rows, needs {self.config.batch_size} before updating")
        c = self.config
        anchor_w = c.anchor_weight if anchor_weight is None else float(anchor_weight)
        a_losses, c_losses = [], []
        for _ in range(int(n)):
            b = self.buffer.sample(c.batch_size, self.rng)
            obs, act, rew, nxt, term = (torch.as_tensor(x) for x in (b.obs, b.action, b.reward, b.next_obs, b.terminated))
            d = self.obs_dim  # the actor's columns come first
            with torch.no_grad():
                target = td_target(rew, term, self.critic_target(nxt, self.actor_target(nxt[:, :d])), c.gamma)
            q = self.critic(obs, act)
            critic_loss = F.mse_loss(q, target)
            self.critic_opt.zero_grad()
            critic_loss.backward()
            nn.utils.clip_grad_norm_(self.critic.parameters(), c.grad_clip)
            self.critic_opt.step()
            a_pi = self.actor(obs[:, :d])
            actor_loss = -self.critic(obs, a_pi).mean()
            if c.action_l2 > 0:
                actor_loss = actor_loss + c.action_l2 * (a_pi ** 2).sum(dim=1).mean()
            if self.anchor is not None and anchor_w > 0:
                with torch.no_grad():
                    a_anchor = self.anchor(obs[:, :d])
                actor_loss = actor_loss + anchor_w * ((a_pi - a_anchor) ** 2).sum(dim=1).mean()
            self.actor_opt.zero_grad()
            if train_actor:
                actor_loss.backward()
                nn.utils.clip_grad_norm_(self.actor.parameters(), c.grad_clip)
                self.actor_opt.step()
            soft_update(self.critic_target, self.critic, c.tau)
            if train_actor:
                soft_update(self.actor_target, self.actor, c.tau)
            self.updates += 1
            a_losses.append(actor_loss.item())
            c_losses.append(critic_loss.item())
        return {"actor_loss": float(np.mean(a_losses)), "critic_loss": float(np.mean(c_losses))}

    def set_anchor(self) -> None:
        """Freeze a copy of the current actor as the anchor of `anchor_weight`."""
        self.anchor = Actor(self.obs_dim, self.action_dim, tuple(self.config.hidden))
        self.anchor.load_state_dict(self.actor.state_dict())
        self.anchor.requires_grad_(False)

    def actor_params(self) -> dict[str, np.ndarray]:
        """Linear layers as w0, b0, w1, b1, ... float32 (NumpyActor.from_params)."""
        out = {}
        linears = [m for m in self.actor.net if isinstance(m, nn.Linear)]
        for i, lin in enumerate(linears):
            out[f"w{i}"] = lin.weight.detach().numpy().astype(np.float32).copy()
            out[f"b{i}"] = lin.bias.detach().numpy().astype(np.float32).copy()
        return out

    def state_dict(self) -> dict:
        return {
            "config": asdict(self.config),
            "obs_dim": self.obs_dim,
            "action_dim": self.action_dim,
            "critic_extra": self.critic_extra,
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "actor_target": self.actor_target.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "updates": self.updates,
            "buffer_added": self.buffer.added,
            "rng": self.rng.bit_generator.state,
            **({"anchor": self.anchor.state_dict()} if self.anchor is not None else {}),
        }

    def save(self, path, extra: dict | None = None, half: bool = False) -> None:
        """Full checkpoint (nets, targets, optimizers, counters); not the buffer rows.
        `half` stores float tensors as float16 (the shipped copy: half the bytes; `load` casts back)."""
        sd = self.state_dict()
        if extra:
            sd["extra"] = extra
        if half:
            sd = _to_half(sd)
        tmp = Path(str(path) + ".tmp")
        torch.save(sd, tmp)
        tmp.replace(path)

    @classmethod
    def from_checkpoint(cls, path) -> "DDPG":
        sd = _read(path)
        cfg = dict(sd["config"])
        cfg["hidden"] = tuple(cfg["hidden"])
        agent = cls(sd["obs_dim"], sd["action_dim"], DDPGConfig(**cfg), critic_extra=int(sd.get("critic_extra", 0)))
        agent._restore(sd)
        return agent

    def load(self, path) -> dict:
        """Restore a checkpoint into this agent; returns its `extra` dict (trainer state)."""
        sd = _read(path)
        if (sd["obs_dim"], sd["action_dim"], int(sd.get("critic_extra", 0))) != (self.obs_dim, self.action_dim, self.critic_extra):
            raise UserError(f"checkpoint {path} is for obs_dim {sd['obs_dim']} + critic_extra {sd.get('critic_extra', 0)}, "
                            f"this agent has {self.obs_dim} + {self.critic_extra}: resume with the same settings")
        self._restore(sd)
        return sd.get("extra", {})

    def _restore(self, sd: dict) -> None:
        for k in ("actor", "critic", "actor_target", "critic_target", "actor_opt", "critic_opt"):
            getattr(self, k).load_state_dict(sd[k])
        if "anchor" in sd:
            self.set_anchor()
            self.anchor.load_state_dict(sd["anchor"])
        self.updates = int(sd["updates"])
        self.buffer.added = int(sd.get("buffer_added", 0))
        if "rng" in sd:
            self.rng.bit_generator.state = sd["rng"]


def _to_half(obj):
    if isinstance(obj, torch.Tensor):
        return obj.half() if obj.is_floating_point() and obj.dim() > 0 else obj
    if isinstance(obj, dict):
        return {k: _to_half(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_to_half(v) for v in obj]
    return obj


def _read(path) -> dict:
    path = Path(path)
    if not path.exists():
        raise MissingWeights(f"DDPG checkpoint {path} not found: run `hnrn train ddpg`")
    return torch.load(path, map_location="cpu", weights_only=False)
