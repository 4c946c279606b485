"""RND (Burda et al., 2018, "Exploration by Random Network Distillation") as URLB's
``agent/rnd.py`` runs it on states, written the plain way (autograd, torch.optim.Adam): a method
with no hand-written path, not in the paper, run with ``--algo rnd``.

A predictor learns to match a fixed random target network on the batch's states (both MLPs of
two hidden layers, orthogonally initialised as URLB's ``weight_init``); the states are batch-
normalised without affine terms and clipped to [-5, 5]. The intrinsic reward is the predictor's
mean squared error on a state, divided by the running standard deviation of that error (URLB's
``utils.RMS``): large where the agent has not been. In the exploration phase each batch first
takes the predictor's step, then is scored, and only that scoring moves the running statistics.

Departures from URLB, each for safex's interface: the reward is scored on the batch of the SAC
update (URLB's DDPG updates every second step at batch 1024); a score outside a learning step
(the episode statistics at each episode's end) normalises the states with the last training
batch's statistics and leaves the running statistics as they are, so that reporting a reward
never changes one; BatchNorm's running statistics are not kept (URLB keeps them, but its module
never leaves train mode, so it never reads them).
"""

from __future__ import annotations

from dataclasses import asdict
from typing import TYPE_CHECKING

import torch
from torch import nn

from safex_cli.agents.base import PlainModule
from safex_cli.agents.shared import track_mean_var, weight_init
from safex_cli.buffer import Batch

if TYPE_CHECKING:
    from safex_cli.config import RunConfig

BN_EPS = 1e-5  # nn.BatchNorm1d's


def _mlp(obs_dim: int, hidden: int, rep_dim: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Linear(obs_dim, hidden),
        nn.ReLU(),
        nn.Linear(hidden, hidden),
        nn.ReLU(),
        nn.Linear(hidden, rep_dim),
    )


class RND(PlainModule):
    """URLB's RND module and the agent's ``update_rnd`` and ``compute_intr_reward``; the keyword
    arguments are :class:`config.RNDConfig`'s fields."""

    metrics = ("rnd_loss",)  # the predictor's loss at the step, as URLB logs it

    def __init__(
        self,
        obs_dim: int,
        hidden: int = 1024,
        rep_dim: int = 512,
        lr: float = 1e-4,
        scale: float = 1.0,
        clip: float = 5.0,
    ):
        super().__init__()
        self.predictor, self.target = _mlp(obs_dim, hidden, rep_dim), _mlp(obs_dim, hidden, rep_dim)
        self.target.requires_grad_(False)
        self.apply(weight_init)
        self.lr, self.scale, self.clip = lr, scale, clip
        # the last training batch's state statistics (scores outside a learning step use them)
        self.register_buffer("obs_mean", torch.zeros(obs_dim))
        self.register_buffer("obs_var", torch.ones(obs_dim))
        # URLB's utils.RMS of the prediction error: mean, variance, count (from epsilon 1e-4)
        self.register_buffer("err_mean", torch.zeros(1))
        self.register_buffer("err_var", torch.ones(1))
        self.register_buffer("err_count", torch.full((), 1e-4, dtype=torch.float64))

    def learned(self) -> list[nn.Parameter]:
        return list(self.predictor.parameters())

    def prediction_error(self, obs: torch.Tensor, learning: bool) -> torch.Tensor:
        """Per state, the mean squared error of the predictor against the target, (B,)."""
        if learning:  # BatchNorm1d in train mode: the batch's own statistics (biased variance)
            self.obs_mean.copy_(obs.mean(0).detach())
            self.obs_var.copy_(obs.var(0, unbiased=False).detach())
        x = ((obs - self.obs_mean) / (self.obs_var + BN_EPS).sqrt()).clamp(-self.clip, self.clip)
        return (self.target(x).detach() - self.predictor(x)).square().mean(-1)

    def update(self, batch: Batch) -> dict[str, torch.Tensor]:
        """URLB's ``update_rnd`` (one Adam step of the predictor on its mean error), then its
        ``compute_intr_reward`` on the same batch, which moves the running statistics."""
        opt = self.optimiser()
        loss = self.prediction_error(batch.obs, learning=True).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        with torch.no_grad():
            err = self.prediction_error(batch.obs, learning=True)
            track_mean_var(err, self.err_mean, self.err_var, self.err_count)
            return {"rnd_loss": loss.detach(), "reward": self._scaled(err)}

    @torch.no_grad()
    def reward(self, batch: Batch) -> torch.Tensor:
        """The intrinsic reward of each transition's state, (B,), from the last training
        batch's state statistics, the running statistics left as they are."""
        return self._scaled(self.prediction_error(batch.obs, learning=False))

    def _scaled(self, err: torch.Tensor) -> torch.Tensor:
        return self.scale * err / (self.err_var.sqrt() + 1e-8)


def build(cfg: RunConfig, obs_dim: int, act_dim: int) -> RND:
    """RND from a run's config (its registry entry names this factory)."""
    return RND(obs_dim, **asdict(cfg.rnd))
