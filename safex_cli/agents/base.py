"""The reward-module interface (URLB-style): an exploration method is a reward plugged into SAC.

A module scores a batch with an intrinsic reward; during the exploration phase the same call also
takes the module's own training step on that batch (sharing its forward pass). In the task phase
the module is frozen and the agent maximises the extrinsic reward.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

import torch

from safex_cli.buffer import Batch

if TYPE_CHECKING:
    from safex_cli.config import RunConfig


class RewardModule(Protocol):
    """What Proto, L2E and RND provide to the SAC update.

    ``reward`` runs inside the update, without autograd (a module that trains with it opens
    ``torch.enable_grad()`` itself), and with ``learn=False`` also at each episode's end, where
    it must change nothing (running statistics move only when it learns)."""

    def reward(self, batch: Batch, learn: bool = False) -> torch.Tensor:
        """Intrinsic reward of each transition, shape (B,); with ``learn`` also train on it."""

    # optional: ``loss``, a 0-d tensor, the module's own loss at its last learning step

    def state_dict(self) -> dict: ...

    def load_state_dict(self, state: dict) -> None: ...


def make_module(
    cfg: RunConfig, obs_dim: int, act_dim: int, device: torch.device | str
) -> RewardModule | None:
    """The exploration module of a run's algorithm, with its section's settings (None for SAC)."""
    from safex_cli.algorithms import REGISTRY

    factory = REGISTRY[cfg.algo].module
    return None if factory is None else factory(cfg, obs_dim, act_dim).to(device)
