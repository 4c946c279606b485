"""The reward-module interface (URLB-style): an exploration method is a reward plugged into SAC."""

from __future__ import annotations

from typing import Protocol

import torch

from safex_cli.buffer import Batch


class RewardModule(Protocol):
    """Learns from the agent's batches and scores them with an intrinsic reward."""

    def update(self, batch: Batch) -> None:
        """One training step on the batch the agent is about to learn from."""

    def reward(self, batch: Batch) -> torch.Tensor:
        """Intrinsic reward of each transition of the batch, shape (B,)."""

    def state_dict(self) -> dict: ...

    def load_state_dict(self, state: dict) -> None: ...
