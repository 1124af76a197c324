"""PPO (clipped surrogate, GAE) for the e2e-rl baseline, in torch; the algorithm only. The
stepping loop is `hnrn_core/training/e2e_rl.py`.

Transitions are flat arrays (one row per robot and step, many robots and worlds mixed); each
row says which row is the same robot's next step (`next_index`, -1 if its trajectory stops
in this batch), so GAE runs over interleaved trajectories without reshaping.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn


@dataclass
class PPOConfig:
    hidden: tuple[int, ...] = (128, 128)
    """Hidden layer sizes of both actor and critic (ReLU), matching NumpyActor's layout."""
    lr: float = 3e-4
    """Learning rate of Adam (actor, critic and log_std)."""
    gamma: float = 0.99
    """Discount per 0.1 s step."""
    gae_lambda: float = 0.95
    """GAE bias/variance trade-off."""
    clip: float = 0.2
    """PPO ratio clip."""
    epochs: int = 4
    """Passes over each batch."""
    minibatch: int = 1024
    """Rows per gradient step."""
    value_coef: float = 0.5
    """Weight of the value loss in the PPO loss."""
    entropy_coef: float = 0.0
    """Weight of the entropy bonus in the PPO loss."""
    max_grad_norm: float = 0.5
    """Gradient norm clip per update."""
    init_log_std: float = -0.5
    """Initial exploration std exp(-0.5) = 0.61 in action units."""


def gae(rewards, values, next_values, terminated, next_index, gamma: float, lam: float) -> tuple[np.ndarray, np.ndarray]:
    """Generalized advantage estimation over interleaved trajectories.

    Row i: r_i, V(s_i), V(s_{i+1}) (used when the trajectory is cut, i.e. truncated by the
    cap or the batch end; ignored when `terminated`), and next_index[i] = row of the same
    robot's next step or -1. Rows must be ordered so that next_index[i] > i (time order).
    delta_i = r_i + gamma * (1 - term_i) * V(s_{i+1}) - V(s_i);  A_i = delta_i + gamma * lam * A_next(i).
    Returns (advantages, returns = advantages + values).
    """
    r = np.asarray(rewards, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    nv = np.asarray(next_values, dtype=np.float64)
    term = np.asarray(terminated, bool)
    nxt = np.asarray(next_index, dtype=np.int64)
    if np.any((nxt >= 0) & (nxt <= np.arange(len(r)))):
        raise ValueError("next_index must point forward in time (next_index[i] > i or -1)")
    if np.any(term & (nxt >= 0)):
        raise ValueError("a terminated row cannot have a next row")
    boot = np.where(nxt >= 0, v[np.maximum(nxt, 0)], nv)
    delta = r + gamma * np.where(term, 0.0, boot) - v
    adv = np.zeros_like(r)
    for i in range(len(r) - 1, -1, -1):
        adv[i] = delta[i] + (gamma * lam * adv[nxt[i]] if nxt[i] >= 0 else 0.0)
    return adv, adv + v


def mlp(sizes: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class GaussianActorCritic(nn.Module):
    """Mean = tanh(MLP(x)) in [-1, 1]^2, state-independent log std; separate critic MLP."""

    def __init__(self, obs_dim: int, action_dim: int = 2, hidden=(128, 128), init_log_std: float = -0.5):
        super().__init__()
        self.actor = mlp([obs_dim, *hidden, action_dim])
        self.critic = mlp([obs_dim, *hidden, 1])
        self.log_std = nn.Parameter(torch.full((action_dim,), float(init_log_std)))

    def mean(self, x: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.actor(x))

    def value(self, x: torch.Tensor) -> torch.Tensor:
        return self.critic(x).squeeze(-1)

    def dist(self, x: torch.Tensor) -> torch.distributions.Normal:
        return torch.distributions.Normal(self.mean(x), self.log_std.exp().expand(x.shape[0], -1))


class PPO:
    """`act` samples for the roll-out; `update` runs the clipped-surrogate epochs on one batch."""

    def __init__(self, obs_dim: int, action_dim: int = 2, config: PPOConfig | None = None, seed: int = 0):
        self.config = config or PPOConfig()
        self.obs_dim, self.action_dim = obs_dim, action_dim
        torch.manual_seed(seed)
        self.rng = np.random.default_rng(seed)
        self.net = GaussianActorCritic(obs_dim, action_dim, self.config.hidden, self.config.init_log_std)
        self.opt = torch.optim.Adam(self.net.parameters(), lr=self.config.lr)
        self.updates = 0
        """Gradient steps done."""

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Sampled actions (unclipped: the world clips), their log-probs, and V(obs)."""
        x = torch.as_tensor(obs, dtype=torch.float32)
        d = self.net.dist(x)
        a = d.sample()
        return a.numpy(), d.log_prob(a).sum(-1).numpy(), self.net.value(x).numpy()

    @torch.no_grad()
    def value(self, obs: np.ndarray) -> np.ndarray:
        return self.net.value(torch.as_tensor(obs, dtype=torch.float32)).numpy()

    def update(self, obs, actions, log_probs, advantages, returns) -> dict:
        cfg = self.config
        obs_t = torch.as_tensor(obs, dtype=torch.float32)
        act_t = torch.as_tensor(actions, dtype=torch.float32)
        logp_t = torch.as_tensor(log_probs, dtype=torch.float32)
        adv = np.asarray(advantages, dtype=np.float64)
        adv_t = torch.as_tensor((adv - adv.mean()) / (adv.std() + 1e-8), dtype=torch.float32)
        ret_t = torch.as_tensor(returns, dtype=torch.float32)
        n = obs_t.shape[0]
        stats = {"actor_loss": [], "critic_loss": [], "entropy": [], "approx_kl": [], "clip_frac": []}
        for _ in range(cfg.epochs):
            perm = torch.as_tensor(self.rng.permutation(n))
            for start in range(0, n, cfg.minibatch):
                idx = perm[start:start + cfg.minibatch]
                d = self.net.dist(obs_t[idx])
                logp = d.log_prob(act_t[idx]).sum(-1)
                ratio = (logp - logp_t[idx]).exp()
                a = adv_t[idx]
                actor_loss = -torch.min(ratio * a, ratio.clamp(1 - cfg.clip, 1 + cfg.clip) * a).mean()
                critic_loss = ((self.net.value(obs_t[idx]) - ret_t[idx]) ** 2).mean()
                entropy = d.entropy().sum(-1).mean()
                loss = actor_loss + cfg.value_coef * critic_loss - cfg.entropy_coef * entropy
                self.opt.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(self.net.parameters(), cfg.max_grad_norm)
                self.opt.step()
                self.updates += 1
                with torch.no_grad():
                    stats["actor_loss"].append(actor_loss.item())
                    stats["critic_loss"].append(critic_loss.item())
                    stats["entropy"].append(entropy.item())
                    stats["approx_kl"].append((logp_t[idx] - logp).mean().item())
                    stats["clip_frac"].append(((ratio - 1).abs() > cfg.clip).float().mean().item())
        return {k: float(np.mean(v)) for k, v in stats.items()}

    def actor_params(self) -> dict[str, np.ndarray]:
        """Mean network as NumpyActor params (w0, b0, ...; w (out, in)) plus log_std."""
        linears = [m for m in self.net.actor if isinstance(m, nn.Linear)]
        out = {}
        for i, lin in enumerate(linears):
            out[f"w{i}"] = lin.weight.detach().numpy().copy()
            out[f"b{i}"] = lin.bias.detach().numpy().copy()
        out["log_std"] = self.net.log_std.detach().numpy().copy()
        return out

    def state_dict(self) -> dict:
        return {"net": self.net.state_dict(), "opt": self.opt.state_dict(), "updates": self.updates,
                "config": asdict(self.config), "obs_dim": self.obs_dim, "rng": self.rng.bit_generator.state,
                "torch_rng": torch.get_rng_state()}

    def load_state_dict(self, state: dict) -> None:
        self.net.load_state_dict(state["net"])
        self.opt.load_state_dict(state["opt"])
        self.updates = int(state["updates"])
        self.rng.bit_generator.state = state["rng"]
        torch.set_rng_state(state["torch_rng"])
