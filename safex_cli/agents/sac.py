"""Soft Actor-Critic (Haarnoja et al., 2018), built for the CPU hot path.

One screen of algorithm: the update takes a batch and a *reward function*, so intrinsic rewards
(Proto, L2E) and the safety transform plug in without touching it. Speed comes from doing the same
work with fewer kernels: the twin critics are one batched network, the actor's backward pass skips the critic's weight gradients,
the actor and entropy coefficient share one fused Adam, and the target update is one foreach lerp.
Nothing in :meth:`SAC.update` synchronises with the host.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from safex_cli.buffer import Batch

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0
RewardFn = Callable[[Batch], torch.Tensor]


@dataclass
class SACConfig:
    """SAC settings of DESIGN.md."""

    lr: float = 3e-4
    batch_size: int = 256
    buffer_size: int = 1_000_000
    tau: float = 0.005
    gamma: float = 0.99
    hidden: int = 256
    warmup_steps: int = 5000
    init_alpha: float = 1.0

    def to_dict(self) -> dict:
        return asdict(self)


def extrinsic(batch: Batch) -> torch.Tensor:
    """The environment's reward: the reward function of plain SAC and of every task phase."""
    return batch.reward


class TwinCritic(nn.Module):
    """Two Q-networks as one: weights stacked on a leading axis of 2, evaluated with bmm."""

    def __init__(self, in_dim: int, hidden: int):
        super().__init__()
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in ((in_dim, hidden), (hidden, hidden), (hidden, 1)):
            bound = 1 / math.sqrt(fan_in)  # nn.Linear's default initialisation, per critic
            self.weights.append(
                nn.Parameter(torch.empty(2, fan_in, fan_out).uniform_(-bound, bound))
            )
            self.biases.append(nn.Parameter(torch.empty(2, 1, fan_out).uniform_(-bound, bound)))

    def forward(self, x: torch.Tensor, detach_weights: bool = False) -> torch.Tensor:
        """Q-values of both critics, shape (2, B). ``detach_weights``: gradients reach x only."""
        h = x.unsqueeze(0).expand(2, -1, -1)
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            if detach_weights:
                w, b = w.detach(), b.detach()
            h = torch.baddbmm(b, h, w)
            if i < 2:
                h = F.relu(h)
        return h.squeeze(-1)


class Actor(nn.Module):
    """Tanh-squashed Gaussian policy, rescaled to the action bounds."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: int, low: np.ndarray, high: np.ndarray):
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(obs_dim, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU()
        )
        self.head = nn.Linear(hidden, 2 * act_dim)
        self.register_buffer("scale", torch.as_tensor((high - low) / 2, dtype=torch.float32))
        self.register_buffer("center", torch.as_tensor((high + low) / 2, dtype=torch.float32))

    def forward(self, obs: torch.Tensor, noise: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """A reparameterised action for each row and its log-probability (noise ~ N(0, I))."""
        mean, log_std = self.head(self.net(obs)).chunk(2, dim=-1)
        log_std = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (torch.tanh(log_std) + 1)
        u = torch.addcmul(mean, log_std.exp(), noise)
        squashed = torch.tanh(u)
        # log N(u) - log|d tanh/du| - log scale, summed over action dimensions
        log_prob = (
            -0.5 * noise.square()
            - log_std
            - 0.5 * math.log(2 * math.pi)
            - torch.log(self.scale * (1 - squashed.square()) + 1e-6)
        ).sum(-1)
        return squashed * self.scale + self.center, log_prob

    def mode(self, obs: torch.Tensor) -> torch.Tensor:
        mean, _ = self.head(self.net(obs)).chunk(2, dim=-1)
        return torch.tanh(mean) * self.scale + self.center


class SAC:
    """The agent: actor, twin critic and its target, learned entropy coefficient."""

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        low: np.ndarray,
        high: np.ndarray,
        cfg: SACConfig | None = None,
        device: str = "cpu",
    ):
        self.cfg = cfg = cfg or SACConfig()
        self.device = torch.device(device)
        self.act_dim = act_dim
        self.actor = Actor(obs_dim, act_dim, cfg.hidden, low, high).to(self.device)
        self.critic = TwinCritic(obs_dim + act_dim, cfg.hidden).to(self.device)
        self.critic_target = TwinCritic(obs_dim + act_dim, cfg.hidden).to(self.device)
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.critic_target.requires_grad_(False)
        self.log_alpha = torch.full(
            (), math.log(cfg.init_alpha), device=self.device, requires_grad=True
        )
        self.target_entropy = -float(act_dim)
        fused = {"fused": True}
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=cfg.lr, **fused)
        # Adam is elementwise, so one optimiser for the actor and alpha equals two with one lr.
        self.actor_opt = torch.optim.Adam(
            [*self.actor.parameters(), self.log_alpha], lr=cfg.lr, **fused
        )
        self._critic_params = list(self.critic.parameters())
        self._target_params = list(self.critic_target.parameters())
        self._noise = torch.empty(2 * cfg.batch_size, act_dim, device=self.device)

    @torch.inference_mode()
    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        """An action for one observation (stochastic unless ``deterministic``)."""
        o = torch.as_tensor(obs, dtype=torch.float32, device=self.device).unsqueeze(0)
        if deterministic:
            a = self.actor.mode(o)
        else:
            a, _ = self.actor(o, torch.randn(1, self.act_dim, device=self.device))
        return a.squeeze(0).cpu().numpy()

    def update(self, batch: Batch, reward_fn: RewardFn = extrinsic) -> None:
        """One gradient step of critic, actor and alpha on ``batch`` with rewards ``reward_fn``."""
        cfg, n = self.cfg, batch.obs.shape[0]
        with torch.no_grad():
            reward = reward_fn(batch)
        noise = self._noise[: 2 * n].normal_()
        alpha = self.log_alpha.detach().exp()
        with torch.no_grad():
            next_a, next_logp = self.actor(batch.next_obs, noise[:n])
            q_next = self.critic_target(torch.cat([batch.next_obs, next_a], -1)).min(0).values
            target = reward + cfg.gamma * (1.0 - batch.terminated) * (q_next - alpha * next_logp)
        q = self.critic(torch.cat([batch.obs, batch.action], -1))
        critic_loss = (q - target).square().mean(1).sum()  # the sum of both critics' MSE
        self.critic_opt.zero_grad(set_to_none=False)
        critic_loss.backward()
        self.critic_opt.step()

        pi, logp = self.actor(batch.obs, noise[n:])
        q_pi = self.critic(torch.cat([batch.obs, pi], -1), detach_weights=True).min(0).values
        actor_loss = (alpha * logp - q_pi).mean()
        alpha_loss = -(self.log_alpha * (logp.detach() + self.target_entropy)).mean()
        self.actor_opt.zero_grad(set_to_none=False)
        (actor_loss + alpha_loss).backward()
        self.actor_opt.step()

        torch._foreach_lerp_(self._target_params, self._critic_params, cfg.tau)

    # --- checkpoints --------------------------------------------------------------------------

    def state_dict(self) -> dict:
        return {
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            "log_alpha": self.log_alpha.detach().clone(),
            "critic_opt": self.critic_opt.state_dict(),
            "actor_opt": self.actor_opt.state_dict(),
        }

    def load_state_dict(self, state: dict) -> None:
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.critic_target.load_state_dict(state["critic_target"])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        self.actor_opt.load_state_dict(state["actor_opt"])
