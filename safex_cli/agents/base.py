"""The reward-module interface (URLB's split): an exploration method is a reward plugged into SAC.

During the exploration phase, each SAC update first calls the module's ``update`` on its batch
(one training step, gradients enabled) and takes the batch's intrinsic reward from it; outside a
training step (at each episode's end, for ``intrinsic_return``) it calls ``reward``, which
changes nothing. In the task phase the module is frozen and the agent maximises the extrinsic
reward.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, ClassVar, Protocol

import torch
from torch import nn

from safex_cli.buffer import Batch

if TYPE_CHECKING:
    from safex_cli.config import RunConfig


class RewardModule(Protocol):
    """What Proto, L2E and RND provide to the SAC update."""

    #: the names of the metrics ``update`` returns, logged as ``explore/<name>`` (``scalars.csv``
    #: needs them before the first step)
    metrics: ClassVar[tuple[str, ...]]

    def update(self, batch: Batch) -> dict[str, torch.Tensor]:
        """One training step on ``batch``, called with gradients enabled (a hand-written step
        opts out with ``torch.no_grad``). Returns its metrics as 0-d tensors on the device (no
        host synchronisation), and, under ``"reward"``, the batch's intrinsic reward (B,) where
        the step computed it on the way: URLB's Proto and RND score the batch inside their
        update, moving their queue or running statistics. Without ``"reward"``, the caller
        scores the batch with :meth:`reward` after the step."""

    def reward(self, batch: Batch) -> torch.Tensor:
        """The intrinsic reward of each transition, shape (B,), changing nothing: no training,
        no queue or running statistic moves (it also scores whole episodes at their end)."""

    def state_dict(self) -> dict: ...

    def load_state_dict(self, state: dict) -> None: ...


class PlainModule(nn.Module):
    """What a reward module written the plain way (autograd, ``torch.optim.Adam``) repeats: its
    Adam, made on first use (after ``.to(device)``, on the parameters where they live) over
    :meth:`learned` at ``self.lr``, and a ``state_dict`` that holds it beside the weights."""

    lr: float

    def learned(self) -> list[nn.Parameter]:
        """The parameters its optimiser steps (all of them, unless a module says otherwise)."""
        return list(self.parameters())

    def optimiser(self) -> torch.optim.Adam:
        if getattr(self, "_opt", None) is None:
            self._opt = torch.optim.Adam(self.learned(), lr=self.lr)
        return self._opt

    def state_dict(self, *args, **kwargs) -> dict:
        state = {"module": super().state_dict()}
        if getattr(self, "_opt", None) is not None:
            state["opt"] = self._opt.state_dict()
        return state

    def load_state_dict(self, state: dict, strict: bool = True) -> None:
        super().load_state_dict(state["module"], strict=strict)
        if "opt" in state:
            self.optimiser().load_state_dict(state["opt"])


def learning_reward(
    module: RewardModule, batch: Batch
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """(intrinsic reward, metrics) of one training step of ``module`` on ``batch``: what the SAC
    update learns from in the exploration phase. Callable from inside the update, which runs
    without autograd."""
    with torch.enable_grad():
        metrics = module.update(batch)
    reward = metrics.pop("reward", None)
    if reward is None:
        with torch.no_grad():
            reward = module.reward(batch)
    return reward, metrics


def make_module(
    cfg: RunConfig, obs_dim: int, act_dim: int, device: torch.device | str
) -> RewardModule | None:
    """The exploration module of a run's algorithm, with its section's settings (None for SAC),
    from the factory its registry entry names."""
    from safex_cli.algorithms import REGISTRY

    where = REGISTRY[cfg.algo].module
    if where is None:
        return None
    module, _, name = where.partition(":")
    factory = getattr(importlib.import_module(module), name)
    return factory(cfg, obs_dim, act_dim).to(device)
