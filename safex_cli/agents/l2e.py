"""L2E, read as ensemble-disagreement exploration (Pathak, Gandhi and Gupta, 2019, "Self-
Supervised Exploration via Disagreement"), on states, the plain module (``impl=reference``):
autograd and torch.optim, written to be read beside URLB's ``agent/disagreement.py`` (its names:
``ensemble``, ``get_disagreement``, ``update_disagreement``, ``compute_intr_reward``).

Five forward models (state, action) -> next state, one hidden layer of 1024 each, learn on the
agent's batch by the mean L2 norm of their errors; the intrinsic reward, taken after that step, is
the (unbiased) variance of their predictions, averaged over the state dimensions: large where the
models have not yet seen enough to agree. URLB's ``nn.Linear`` initialisation is kept (its
``Disagreement`` applies no ``weight_init``). ``agents/l2e_fast.py`` is the same step with the
five models as one batched network and a hand-written backward (``impl=auto``, the default), a
subclass of this one; ``tests/test_explore.py`` checks both against URLB's step.

Departure from URLB, for safex's interface: the reward is scored on the batch of the SAC update
(URLB's DDPG updates every second step at batch 1024).
"""

from __future__ import annotations

from dataclasses import asdict
from typing import TYPE_CHECKING

import torch
from torch import nn

from safex_cli.agents.base import PlainModule
from safex_cli.backends import pick
from safex_cli.buffer import Batch

if TYPE_CHECKING:
    from safex_cli.config import RunConfig


class Disagreement(PlainModule):
    """URLB's ``Disagreement`` module and the agent's ``update_disagreement`` and
    ``compute_intr_reward``; the keyword arguments are :class:`config.L2EConfig`'s fields."""

    BACKEND = "safex_cli.agents.l2e_fast:FastDisagreement"
    metrics = ("disagreement_loss",)  # the mean L2 error of the step, as URLB logs it

    def __init__(
        self, obs_dim: int, act_dim: int, n_models: int = 5, hidden: int = 1024, lr: float = 1e-4
    ):
        super().__init__()
        self.build(obs_dim + act_dim, obs_dim, n_models, hidden)  # its weights: the first draws
        self.lr = lr

    def build(self, in_dim: int, out_dim: int, n_models: int, hidden: int) -> None:
        """The forward models (state, action) -> next state."""
        self.ensemble = nn.ModuleList(
            [
                nn.Sequential(nn.Linear(in_dim, hidden), nn.ReLU(), nn.Linear(hidden, out_dim))
                for _ in range(n_models)
            ]
        )

    def forward(self, obs: torch.Tensor, action: torch.Tensor, next_obs: torch.Tensor):
        """Each model's L2 error on each transition, (B, models)."""
        x = torch.cat([obs, action], dim=-1)
        errors = [
            torch.norm(next_obs - model(x), dim=-1, p=2, keepdim=True) for model in self.ensemble
        ]
        return torch.cat(errors, dim=1)

    def get_disagreement(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        x = torch.cat([obs, action], dim=-1)
        preds = torch.stack([model(x) for model in self.ensemble], dim=0)
        return torch.var(preds, dim=0).mean(dim=-1)

    def update(self, batch: Batch) -> dict[str, torch.Tensor]:
        """URLB's ``update_disagreement``: one step of every model on the mean L2 norm of its
        error. The reward is then :meth:`reward`'s, from the models after the step."""
        loss = self(batch.obs, batch.action, batch.next_obs).mean()
        opt = self.optimiser()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        return {"disagreement_loss": loss.detach()}

    @torch.no_grad()
    def reward(self, batch: Batch) -> torch.Tensor:
        """URLB's ``compute_intr_reward``: the disagreement of the models."""
        return self.get_disagreement(batch.obs, batch.action)


def build(cfg: RunConfig, obs_dim: int, act_dim: int) -> Disagreement:
    """L2E from a run's config (its registry entry names this factory): the plain module with
    ``impl=reference``, else its backend."""
    return pick(Disagreement, cfg.impl)(obs_dim, act_dim, **asdict(cfg.l2e))
