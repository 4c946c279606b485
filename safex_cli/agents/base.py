"""The reward-module interface (URLB's split): an exploration method is a reward plugged into SAC.

During the exploration phase, before each SAC update, the run calls the module's ``update`` on
the batch (one training step, gradients enabled: :func:`learning_reward`) and takes the batch's
intrinsic reward from it, then gives that reward to ``SAC.update`` (``rewards.training_step``),
as URLB's agents call ``update_proto`` and ``compute_intr_reward`` before the actor-critic's
step; outside a training step (at each episode's end, for ``intrinsic_return``) it calls
``reward``, which changes nothing. In the task phase the module is frozen and the agent maximises
the extrinsic reward.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, ClassVar, Protocol

import torch
from torch import nn

from safex_cli.buffer import Batch
from safex_cli.errors import SafexError

if TYPE_CHECKING:
    from safex_cli.config import RunConfig


class RewardModule(Protocol):
    """What Proto, L2E, RND and ICM provide to the SAC update, which learns from their reward."""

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


# the layout of a reward module's checkpoint: "module" (its nn.Module state dict), "opt" (its
# optimiser's, once made) and what a module adds; 0 (no "format"), the layouts before it was
# numbered, each backend's own (``PlainModule.older_layout``)
CHECKPOINT_FORMAT = 1


class PlainModule(nn.Module):
    """What a reward module written the plain way (autograd, ``torch.optim.Adam``) repeats: its
    Adam, made on first use (after ``.to(device)``, on the parameters where they live) over
    :meth:`learned` at ``self.lr``, and a ``state_dict`` that holds it beside the weights, in the
    one layout of every module and backend (``CHECKPOINT_FORMAT``).

    A hand-written backend subclasses its plain module and names itself in the plain class's
    ``BACKEND`` (``backends.pick``)."""

    BACKEND: ClassVar[str | None] = None
    lr: float

    def learned(self) -> list[nn.Parameter]:
        """The parameters its optimiser steps (all of them, unless a module says otherwise)."""
        return list(self.parameters())

    def optimiser(self) -> torch.optim.Adam:
        if getattr(self, "_opt", None) is None:
            self._opt = torch.optim.Adam(self.learned(), lr=self.lr)
        return self._opt

    def state_dict(self, *args, **kwargs) -> dict:
        state = {"format": CHECKPOINT_FORMAT, "module": super().state_dict()}
        if getattr(self, "_opt", None) is not None:
            state["opt"] = self._opt.state_dict()
        return state

    def load_state_dict(self, state: dict, strict: bool = True) -> None:
        if int(state.get("format", 0)) > CHECKPOINT_FORMAT:
            raise SafexError(
                f"the exploration module's checkpoint has layout {state['format']}, of a newer "
                f"safex (this one reads up to {CHECKPOINT_FORMAT}): resume it with that safex."
            )
        if "module" not in state:
            state = self.older_layout(state)
        super().load_state_dict(state["module"], strict=strict)
        if "opt" in state:
            self.optimiser().load_state_dict(state["opt"])

    def older_layout(self, state: dict) -> dict:
        """A checkpoint of the layout before ``CHECKPOINT_FORMAT`` 1 in this one (the plain
        modules' was the same; a backend that saved otherwise says how)."""
        return state


def learning_reward(
    module: RewardModule, batch: Batch
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """(intrinsic reward, metrics) of one training step of ``module`` on ``batch``, URLB's
    module update and then its reward: what the SAC update then learns from in the exploration
    phase. Callable where autograd is off (a run's training step, ``rewards.training_step``)."""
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
    from the factory its registry entry names (in the plain file: the factory picks the plain
    module or its backend by ``cfg.impl``, ``backends.pick``)."""
    from safex_cli.algorithms import REGISTRY

    where = REGISTRY[cfg.algo].module
    if where is None:
        return None
    module, _, name = where.partition(":")
    factory = getattr(importlib.import_module(module), name)
    return factory(cfg, obs_dim, act_dim).to(device)
