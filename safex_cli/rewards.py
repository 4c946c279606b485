"""Reward composition: what the agent maximises in each phase, the extrinsic reward, the
exploration module's (Proto, L2E, RND, ICM: ``agents/base.py``) and the safety transform
``r * (1 + alpha * safety(s))`` (or its sign-aware form) on top (``safety/shaping.py``), with
their statistics.

A training step is URLB's, in the open (:func:`training_step`): the reward side learns on the
batch first (the safety model's step, then the exploration module's ``update`` and its
``reward``: :meth:`Rewards.step`), then SAC's update learns from the rewards it gave. No learner
learns inside another's update.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from safex_cli.agents.base import learning_reward, make_module
from safex_cli.backends import pick
from safex_cli.buffer import Batch, ReplayBuffer
from safex_cli.config import RunConfig
from safex_cli.errors import SafexError
from safex_cli.pretraining import check_model
from safex_cli.safety.labels import DEFAULT_EPS, default_c
from safex_cli.safety.learner import SafetyLearner, SafetyModel
from safex_cli.safety.model import INPUT_NORM, load_safety_model
from safex_cli.safety.shaping import SafetyShaping, alpha_at
from safex_cli.scalars import (
    EXPLORE_SUMS,
    SAFETY_TAGS,
    OwnStates,
    StepStats,
    explore_row,
    explore_tags,
    safety_row,
)
from safex_cli.streams import Streams

if TYPE_CHECKING:  # a type hint only: the reward side needs no SAC to run
    from safex_cli.agents.sac import SAC


class Rewards:
    """The reward side of a run: the extrinsic reward, the exploration module of Proto or L2E
    and the safety transform, combined per phase; plus their per-episode statistics.
    """

    def __init__(
        self,
        cfg: RunConfig,
        obs_dim: int,
        act_dim: int,
        device: torch.device | str,
        streams: Streams | None = None,
    ):
        """``streams``: the run's (by default, the seed's own)."""
        streams = streams if streams is not None else Streams(cfg.seed, device)
        self.cfg = cfg
        self.alpha = torch.zeros((), device=device)
        with streams.building("explorer_init"):
            self.explorer = make_module(cfg, obs_dim, act_dim, device)
        if self.explorer is not None and hasattr(self.explorer, "generator"):
            self.explorer.generator = streams.torch["explorer"]
        self.explore_tags = explore_tags(self.explorer)
        metrics = () if self.explorer is None else tuple(self.explorer.metrics)
        self.explore_stats = StepStats((*EXPLORE_SUMS, *metrics), device)
        self._zero = torch.zeros((), device=device)  # a metric a step did not compute (bench/)
        self.batch = cfg.batch_size
        # Proto's queue pointer is Python state: keep the modules out of a compiled update.
        self._explore = None if self.explorer is None else torch.compiler.disable(self._learn)
        self.safety_stats = torch.zeros(2, device=device)  # summed by SafetyShaping
        self.own_states = OwnStates()  # the model on the agent's finished episodes
        self.safety: SafetyLearner | None = None
        self.shaping: SafetyShaping | None = None
        self.exploring = True  # the phase: exploration (True) or task
        # the agent's own episodes are labelled on the scale of the safety model's labels
        self.label_c, self.label_eps = default_c(cfg.env_id), DEFAULT_EPS
        self.terminal = "zero"  # the reading of a terminated episode's final observation
        self.clip: tuple[float, float] | None = None  # shaping.clip: the labels' range
        if cfg.safety:
            with streams.building("safety_init"):  # its weights are then loaded
                model, saved = load_safety_model(
                    Path(cfg.safety_model), cfg.env_id, obs_dim, pick(SafetyModel, cfg.impl),
                    cfg.env_kwargs,
                )  # fmt: skip
            self.safety = pick(SafetyLearner, cfg.impl)(model.to(device), lr=cfg.shaping.lr)
            self.label_c = float(saved.get("safety_c", self.label_c))
            self.label_eps = float(saved.get("safety_eps", self.label_eps))
            self.terminal = str(saved.get("safety_terminal", "zero"))
            check_model(cfg, saved)  # the shaping settings it can serve
            if cfg.shaping.clip:
                self.clip = tuple(float(v) for v in saved["label_range"])
            self.shaping = SafetyShaping(
                self.safety,
                self.alpha,
                cfg.shaping.learn,
                self.safety_stats,
                self.clip,
                final_states=self.terminal == "formula",
                form=cfg.shaping.form,
            )

    def _learn(self, batch: Batch) -> torch.Tensor:
        """The module's training step and intrinsic reward, its statistics kept on the device."""
        r, metrics = learning_reward(self.explorer, batch)
        values = {name: metrics.get(name, self._zero) for name in self.explorer.metrics}
        self.explore_stats.add({"reward_sum": r.sum(), "reward_sq_sum": torch.dot(r, r), **values})
        return r

    def scalars(self, updates: int) -> dict[str, float | str]:
        """The module's and the safety model's means since the last call (``updates``: the SAC
        updates since then, one safety call each)."""
        out: dict[str, float | str] = {}
        explore = self.explore_stats.take()
        if explore is not None:
            out.update(zip(self.explore_tags, explore_row(explore, self.batch), strict=True))
        if self.safety is not None and updates > 0:
            sums = self.safety_stats.tolist()
            self.safety_stats.zero_()
            row = safety_row(sums, updates, self.batch, self.cfg.shaping.learn)
            out.update(zip(SAFETY_TAGS[:2], row, strict=True))
        if self.safety is not None:
            out.update(zip(SAFETY_TAGS[2:], self.own_states.take(), strict=True))
        return out

    def step(self, batch: Batch) -> torch.Tensor:
        """The reward side's training step on ``batch`` and the rewards (B,) SAC then learns
        from: the safety model's step and prediction (with the safety model), the exploration
        module's ``update`` and ``reward`` (Proto, L2E, ..., in the exploration phase) or the
        environment's reward, then the shaping."""
        return reward_step(batch, self._explore if self.exploring else None, self.shaping)

    def set_phase(self, phase: str) -> None:
        """``explore``: the module's intrinsic reward is learnt from; ``task``: the extrinsic."""
        self.exploring = phase == "explore"

    def set_episode(self, episode: int) -> None:
        self.alpha.fill_(self.alpha_at(episode))

    def alpha_at(self, episode: int) -> float:
        """The safety coefficient of an episode (0 without the safety model)."""
        if not self.cfg.safety:
            return 0.0
        return alpha_at(episode, self.cfg.episodes_per_phase, self.cfg.shaping.alpha_start)

    @torch.no_grad()
    def episode_stats(self, buffer: ReplayBuffer, slots: np.ndarray) -> tuple[float, object]:
        """(intrinsic return, mean predicted safety or '') of the episode held in ``slots``."""
        if self.explorer is None and self.safety is None:
            return 0.0, ""
        batch = buffer.batch_at(torch.from_numpy(slots)).to(self.alpha.device)
        intrinsic = 0.0
        if self.explorer is not None:
            intrinsic = float(self.explorer.reward(batch).sum(dtype=torch.float64))
        if self.safety is None:
            return intrinsic, ""
        pred = self.safety.model(batch.obs)
        self.own_states.add(pred.cpu().numpy())
        return intrinsic, round(float(pred.mean()), 6)

    def state_dict(self) -> dict:
        return {
            "safety": self.safety.state_dict() if self.safety else None,
            "safety_input_norm": INPUT_NORM if self.safety else None,
            "explorer": self.explorer.state_dict() if self.explorer is not None else None,
            "explore_stats": self.explore_stats.state_dict(),
            "safety_stats": self.safety_stats.clone(),
            "own_states": self.own_states.state_dict(),
        }

    def load_state_dict(self, state: dict) -> None:
        if self.safety is not None:
            if state.get("safety_input_norm") != INPUT_NORM:
                raise SafexError(
                    "the run's checkpoint holds a safety model of an older safex, whose input "
                    "normalisation divides a dimension constant in the demonstrations by 1e-6: "
                    "start the run again with --force."
                )
            self.safety.load_state_dict(state["safety"])
        if self.explorer is not None:
            self.explorer.load_state_dict(state["explorer"])
        if "explore_stats" in state:  # checkpoints of an older safex have no scalars
            self.explore_stats.load_state_dict(state["explore_stats"])
            self.safety_stats.copy_(state["safety_stats"])
        if "own_states" in state:  # checkpoints of an older safex have no such diagnostics
            self.own_states.load_state_dict(state["own_states"])


def reward_step(
    batch: Batch,
    explore: Callable[[Batch], torch.Tensor] | None = None,
    shaping: SafetyShaping | None = None,
) -> torch.Tensor:
    """The rewards (B,) SAC learns from on ``batch``, each learner of the reward side taking its
    step on the way, in this order: the safety model's (``shaping``), then the exploration
    module's (``explore``: its ``update`` then its ``reward``), whose reward replaces the
    environment's; then the shaping."""
    pred = None if shaping is None else shaping.predict(batch)
    reward = batch.reward if explore is None else explore(batch)
    return reward if shaping is None else shaping.shape(reward, pred)


def training_step(
    agent: SAC, reward: Callable[[Batch], torch.Tensor]
) -> Callable[..., dict[str, torch.Tensor] | None]:
    """One training step of a run, ``step(batch, noise=None, diagnostics=True)``: the reward
    side's step on the batch (``reward``: a run's :meth:`Rewards.step`), then SAC's update on the
    rewards it gave. What ``--compile`` compiles, whole: the shaping traced with the update (the
    exploration modules stay eager, ``Rewards._explore``)."""

    @torch.no_grad()  # as the rewards always were: each learner opens autograd where it learns
    def step(
        batch: Batch, noise: torch.Tensor | None = None, diagnostics: bool = True
    ) -> dict[str, torch.Tensor] | None:
        return agent.update(batch, reward(batch), diagnostics, noise)

    return step
