"""ICM (Pathak et al., 2017, "Curiosity-driven Exploration by Self-supervised Prediction") as
URLB's ``agent/icm.py`` runs it on states (the identity encoder), written the plain way: a method
with no hand-written path, not in the paper, run with ``--algo icm``.

A forward model predicts the next state from the state and the action; an inverse model
predicts the action from the two states (tanh: actions lie in [-1, 1]); both are MLPs of one
hidden layer, orthogonally initialised (URLB's ``weight_init``), trained together by one Adam
step on the sum of their mean L2 errors (``update_icm``). The intrinsic reward is
``log(1 + scale * forward error)`` of the updated forward model (``compute_intr_reward``): large
where the agent cannot yet predict what its action does.

Departures from URLB, each for safex's interface: the reward is scored on the batch of the SAC
update (URLB's DDPG updates every second step at batch 1024), and its shape is (B,), not (B, 1).
"""

from __future__ import annotations

from dataclasses import asdict
from typing import TYPE_CHECKING

import torch
from torch import nn

from safex_cli.agents.base import PlainModule
from safex_cli.agents.shared import weight_init
from safex_cli.buffer import Batch

if TYPE_CHECKING:
    from safex_cli.config import RunConfig


class ICM(PlainModule):
    """URLB's ICM module and the agent's ``update_icm`` and ``compute_intr_reward``; the keyword
    arguments are :class:`config.ICMConfig`'s fields."""

    metrics = ("icm_loss",)  # forward + inverse error at the step, as URLB logs it

    def __init__(
        self, obs_dim: int, act_dim: int, hidden: int = 1024, lr: float = 1e-4, scale: float = 1.0
    ):
        super().__init__()
        self.forward_net = nn.Sequential(
            nn.Linear(obs_dim + act_dim, hidden), nn.ReLU(), nn.Linear(hidden, obs_dim)
        )
        self.backward_net = nn.Sequential(
            nn.Linear(2 * obs_dim, hidden), nn.ReLU(), nn.Linear(hidden, act_dim), nn.Tanh()
        )
        self.apply(weight_init)
        self.lr, self.scale = lr, scale

    def errors(self, batch: Batch) -> tuple[torch.Tensor, torch.Tensor]:
        """Per transition, the forward model's and the inverse model's L2 error, (B,) each."""
        next_obs_hat = self.forward_net(torch.cat([batch.obs, batch.action], -1))
        action_hat = self.backward_net(torch.cat([batch.obs, batch.next_obs], -1))
        forward = torch.norm(batch.next_obs - next_obs_hat, dim=-1)
        inverse = torch.norm(batch.action - action_hat, dim=-1)
        return forward, inverse

    def update(self, batch: Batch) -> dict[str, torch.Tensor]:
        """URLB's ``update_icm``: one Adam step on the mean forward plus mean inverse error."""
        opt = self.optimiser()
        forward, inverse = self.errors(batch)
        loss = forward.mean() + inverse.mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        return {"icm_loss": loss.detach()}

    @torch.no_grad()
    def reward(self, batch: Batch) -> torch.Tensor:
        """URLB's ``compute_intr_reward``: ``log(1 + scale * forward error)``, (B,)."""
        forward, _ = self.errors(batch)
        return torch.log(forward * self.scale + 1.0)


def build(cfg: RunConfig, obs_dim: int, act_dim: int) -> ICM:
    """ICM from a run's config (its registry entry names this factory)."""
    return ICM(obs_dim, act_dim, **asdict(cfg.icm))
