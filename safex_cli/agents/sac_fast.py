"""SAC's hand-written backend (``impl=auto``): a subclass of the plain module ``agents/sac.py``,
whose update it takes in the same order, built for the CPU hot path.

It is fast because each step is done with few kernels: the twin critics are one batched network,
the backward passes are written by hand (``nets.py``) into preallocated gradients, the actor's
pass through the critic skips the critic's weight gradients (which the textbook computes and
throws away), one fused Adam serves the actor and alpha, and the target update is one foreach
lerp. Nothing in :meth:`FastSAC.update` synchronises with the host: it returns the per-update
sums of ``SUMS``, one kernel each over tensors the step has anyway, which :meth:`FastSAC.tags`
turns into the plain module's values. ``tests/test_sac.py`` takes
one whole step of it and of the plain module from the same weights and compares.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from safex_cli.agents.sac import LOG_STD_MAX, LOG_STD_MIN, SAC
from safex_cli.buffer import Batch
from safex_cli.nets import BatchedMLP, FusedAdam
from safex_cli.scalars import SAC_TAGS


class FastActor(torch.nn.Module):
    """Tanh-squashed Gaussian policy rescaled to the action bounds, with its own backward."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: int, low: np.ndarray, high: np.ndarray):
        super().__init__()
        self.act_dim = act_dim
        self.mlp = BatchedMLP(1, [obs_dim, hidden, hidden, 2 * act_dim])
        self.register_buffer("scale", torch.as_tensor((high - low) / 2, dtype=torch.float32))
        self.register_buffer("center", torch.as_tensor((high + low) / 2, dtype=torch.float32))

    def forward(
        self, obs: torch.Tensor, noise: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, dict]:
        """Reparameterised actions, their log-probabilities, and what :meth:`backward` needs."""
        out, inputs = self.mlp(obs)
        mean, raw = out[0].split(self.act_dim, dim=-1)
        t = torch.tanh(raw)
        log_std = (t + 1).mul_(0.5 * (LOG_STD_MAX - LOG_STD_MIN)).add_(LOG_STD_MIN)
        std = log_std.exp()
        s = torch.addcmul(mean, std, noise).tanh_()
        one_minus_s2 = 1 - s * s
        jac = self.scale * one_minus_s2 + 1e-6  # |d action / du| (+ eps, as in the log below)
        log_prob = (noise * noise).mul_(-0.5).sub_(log_std).sub_(jac.log()).sum(
            -1
        ) - 0.5 * math.log(2 * math.pi) * self.act_dim
        action = torch.addcmul(self.center, s, self.scale)
        cache = {
            "inputs": inputs,
            "t": t,
            "std": std,
            "s": s,
            "one_minus_s2": one_minus_s2,
            "jac": jac,
            "noise": noise,
        }
        return action, log_prob, cache

    def backward(self, d_action: torch.Tensor, d_logp: torch.Tensor, cache: dict) -> None:
        """Write the parameter gradients of ``sum(d_action * action) + sum(d_logp * log_prob)``."""
        s, std, t, noise = cache["s"], cache["std"], cache["t"], cache["noise"]
        d_logp = d_logp.unsqueeze(-1)
        # du = (1 - s^2) * (scale * d_action + d_logp * 2 s scale / jac)
        du = (d_action + d_logp * 2 * s / cache["jac"]).mul_(self.scale).mul_(cache["one_minus_s2"])
        d_log_std = (du * std * noise).sub_(d_logp)
        d_raw = d_log_std.mul_(1 - t * t).mul_(0.5 * (LOG_STD_MAX - LOG_STD_MIN))
        self.mlp.backward(torch.cat([du, d_raw], -1).unsqueeze(0), cache["inputs"])

    def mode(self, obs: torch.Tensor) -> torch.Tensor:
        out, _ = self.mlp(obs)
        return torch.tanh(out[0, :, : self.act_dim]) * self.scale + self.center


# the per-update sums FastSAC.update returns, by name (FastSAC.tags turns them into SAC_TAGS')
SUMS = (
    "critic_d_q_sq",  # |d_q|^2 = (4/n^2) sum (q - target)^2
    "actor_neg_min_q",  # -(1/n) sum_b min_k Q_k(s, pi(s))
    "alpha",
    "alpha_grad_product",  # alpha * g
    "alpha_loss",  # log(alpha) * g
    "alpha_grad",  # g = -(mean log pi + H)
    "q_sum",  # sum of Q over both critics and the batch
    "reward_sum",  # sum of the rewards the update learnt from
)


class FastSAC(SAC):
    """:class:`agents.sac.SAC` on the hand-written path: its actor, its twin critic as one
    batched network and its target, the learned entropy coefficient."""

    BACKEND = None
    STATS = SUMS
    NETS = ("actor", "critic", "critic_target")
    OPTIMIZERS = ("critic_opt", "actor_opt")

    def build(self, low: np.ndarray, high: np.ndarray) -> None:
        obs_dim, act_dim, cfg = self.obs_dim, self.act_dim, self.cfg
        self.actor = FastActor(obs_dim, act_dim, cfg.hidden, low, high).to(self.device)
        sizes = [obs_dim + act_dim, cfg.hidden, cfg.hidden, 1]
        self.critic = BatchedMLP(2, sizes).to(self.device)
        self.critic_target = BatchedMLP(2, sizes).to(self.device)
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.critic_target.requires_grad_(False)
        self.critic_opt = FusedAdam(list(self.critic.parameters()), lr=cfg.lr)
        # Adam is elementwise, so one optimiser for the actor and alpha equals two with one lr.
        self.actor_opt = FusedAdam([*self.actor.parameters(), self.log_alpha], lr=cfg.lr)
        self._critic_params = list(self.critic.parameters())
        self._target_params = list(self.critic_target.parameters())

    def mode(self, obs: torch.Tensor) -> torch.Tensor:
        return self.actor.mode(obs)

    def sample(self, obs: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        return self.actor(obs, noise)[0]

    @torch.no_grad()
    def update(
        self,
        batch: Batch,
        reward: torch.Tensor | None = None,
        diagnostics: bool = True,
        noise: torch.Tensor | None = None,
    ) -> dict[str, torch.Tensor] | None:
        """:meth:`SAC.update`'s step; returns, with ``diagnostics``, the sums of ``SUMS``."""
        cfg, n = self.cfg, batch.obs.shape[0]
        reward = batch.reward if reward is None else reward
        noise = self.update_noise(n) if noise is None else noise
        alpha = self.log_alpha.exp()

        # Critic: regress both Q-networks on the soft Bellman target.
        next_a, next_logp, _ = self.actor(batch.next_obs, noise[:n])
        q_next, _ = self.critic_target(torch.cat([batch.next_obs, next_a], -1))
        soft_v = q_next.squeeze(-1).amin(0).sub_(alpha * next_logp)
        target = torch.addcmul(reward, 1.0 - batch.terminated, soft_v, value=cfg.gamma)
        q, inputs = self.critic(torch.cat([batch.obs, batch.action], -1))
        # d/dq of sum_k mean_b (q_kb - target_b)^2
        d_q = (q.squeeze(-1) - target).mul_(2.0 / n).unsqueeze(-1)
        if diagnostics:  # sums only: tags() scales them (few kernels per step)
            d_q_sq = torch.dot(d_q.view(-1), d_q.view(-1))  # (4/n) sum_k mean_b (q - target)^2
            q_sum = q.sum()
        self.critic.backward(d_q, inputs)
        self.critic_opt.step()

        # Actor and alpha: minimise mean(alpha * logp - min_k Q_k(s, pi(s))) with the new critic.
        pi, logp, cache = self.actor(batch.obs, noise[n:])
        x = torch.cat([batch.obs, pi], -1)
        q_pi, inputs = self.critic(x)
        q_pi = q_pi.squeeze(-1)
        d_qpi = torch.stack([q_pi[0] <= q_pi[1], q_pi[0] > q_pi[1]]).to(x.dtype).mul_(-1.0 / n)
        if diagnostics:  # -(1/n) sum_b min_k Q_k(s, pi(s)): d_qpi is the mask of the min
            min_q = torch.dot(d_qpi.view(-1), q_pi.reshape(-1))
        d_x = self.critic.backward(
            d_qpi.unsqueeze(-1), inputs, weight_grads=False, input_grad=True
        ).sum(0)
        self.actor.backward(d_x[:, self.obs_dim :], (alpha / n).expand(n), cache)
        self.log_alpha.grad.copy_((logp + self.target_entropy).mean().neg_())
        if diagnostics:
            grad = self.log_alpha.grad  # -(mean log pi + target entropy)
            stats = {
                "critic_d_q_sq": d_q_sq,
                "actor_neg_min_q": min_q,
                "alpha": alpha,
                "alpha_grad_product": alpha * grad,
                "alpha_loss": self.log_alpha * grad,
                "alpha_grad": grad,
                "q_sum": q_sum,
                "reward_sum": reward.sum(),
            }
        self.actor_opt.step()

        torch._foreach_lerp_(self._target_params, self._critic_params, cfg.tau)
        return stats if diagnostics else None

    def tags(self, means: dict[str, float], batch: int) -> dict[str, float]:
        """The per-update sums (``SUMS``), averaged over the updates, -> the values of
        ``scalars.SAC_TAGS``, by tag.

        The update keeps one kernel per value and leaves the linear parts to this: with ``n``
        the batch, H the target entropy and ``g = -(mean log pi + H)`` (alpha's gradient), the
        sums are ``|d_q|^2 = (4/n^2) sum (q - target)^2``, ``-(1/n) sum min_k Q``, alpha,
        ``alpha g``, ``log(alpha) g`` (alpha's loss), ``g``, ``sum Q`` over both critics and the
        batch's reward sum."""
        m, n, h = means, batch, self.target_entropy
        alpha = m["alpha"]
        return dict(zip(SAC_TAGS, (
            m["critic_d_q_sq"] * n / 4,  # the sum over the twin critics of the mean squared error
            -m["alpha_grad_product"] - h * alpha + m["actor_neg_min_q"],  # mean(a log pi - min Q)
            alpha,
            m["alpha_loss"],
            m["alpha_grad"] + h,
            m["q_sum"] / (2 * n),
            m["reward_sum"] / n,
        ), strict=True))  # fmt: skip
