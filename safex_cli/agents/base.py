"""The reward-module interface (URLB-style): an exploration method is a reward plugged into SAC.

A module scores a batch with an intrinsic reward; during the exploration phase the same call also
takes the module's own training step on that batch (sharing its forward pass). In the task phase
the module is frozen and the agent maximises the extrinsic reward.
"""

from __future__ import annotations

from dataclasses import asdict
from typing import TYPE_CHECKING, Protocol

import torch

from safex_cli.buffer import Batch

if TYPE_CHECKING:
    from safex_cli.config import RunConfig


class RewardModule(Protocol):
    """What Proto and L2E provide to the SAC update."""

    def reward(self, batch: Batch, learn: bool = False) -> torch.Tensor:
        """Intrinsic reward of each transition, shape (B,); with ``learn`` also train on it."""

    def state_dict(self) -> dict: ...

    def load_state_dict(self, state: dict) -> None: ...


def make_module(
    cfg: RunConfig, obs_dim: int, act_dim: int, device: torch.device
) -> RewardModule | None:
    """The exploration module of a run's algorithm, with its section's settings (None for SAC)."""
    if cfg.algo == "proto":
        from safex_cli.agents.proto import Proto

        return Proto(obs_dim, **asdict(cfg.proto)).to(device)
    if cfg.algo == "l2e":
        from safex_cli.agents.l2e import Disagreement

        return Disagreement(obs_dim, act_dim, **asdict(cfg.l2e)).to(device)
    return None
