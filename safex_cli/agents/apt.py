"""APT on states (Liu and Abbeel, 2021, "Behavior From the Void: Unsupervised Active
Pre-Training") as URLB's ``state_apt`` runs it (``agent/icm_apt.py`` with ``state_flag``, its
reward ``utils.PBE``), written the plain way: a method with no hand-written path, not in the
paper, run with ``--algo apt``.

The intrinsic reward is a particle-based estimate of the entropy of the visited states: on the
batch's next states, each state's distances to its k = 12 nearest states of the batch (itself
among them, at 0) are divided by the running mean of all such distances (URLB's ``RMS``, whose
first value is the mean), less ``knn_clip`` and floored at 0, averaged over the k, and taken as
``log(1 + .)``: large where the batch's states lie apart. Nothing is learnt.

Departures from URLB, each for safex's interface: URLB's ``state_apt`` also trains an ICM
(encoder, forward and backward models) whose encoder the reward never reads under
``state_flag``; it is left out, as nothing it learns reaches the reward or the agent. The reward
is scored on the batch of the SAC update (URLB's DDPG updates every second step at batch 1024),
with k bounded by the batch (an episode scored alone can be shorter than 12). A score outside a
learning step (the episode statistics at each episode's end) divides by the running mean this
batch would give, leaving the running statistics as they are: URLB scores only inside its update,
after moving them, and the mean before any update is 0.
"""

from __future__ import annotations

from dataclasses import asdict
from typing import TYPE_CHECKING

import torch

from safex_cli.agents.base import PlainModule
from safex_cli.agents.shared import distances, nearest, track_mean_var
from safex_cli.buffer import Batch

if TYPE_CHECKING:
    from safex_cli.config import RunConfig


class APT(PlainModule):
    """URLB's ``utils.PBE`` on states and the agent's ``compute_intr_reward``; the keyword
    arguments are :class:`config.APTConfig`'s fields."""

    metrics = ()  # it learns nothing, so it logs no loss

    def __init__(
        self,
        obs_dim: int,
        knn_k: int = 12,
        knn_clip: float = 1e-4,
        knn_avg: bool = True,
        knn_rms: bool = True,
    ):
        super().__init__()
        self.knn_k, self.knn_clip, self.knn_avg, self.knn_rms = knn_k, knn_clip, knn_avg, knn_rms
        # URLB's RMS of the distances: mean, variance, count (from epsilon 1e-4)
        self.register_buffer("dist_mean", torch.zeros(1))
        self.register_buffer("dist_var", torch.ones(1))
        self.register_buffer("dist_count", torch.full((), 1e-4, dtype=torch.float64))

    @torch.no_grad()
    def update(self, batch: Batch) -> dict[str, torch.Tensor]:
        """URLB's ``compute_intr_reward`` inside its update: the batch scored, the running
        statistics moved."""
        return {"reward": self.pbe(batch.next_obs, move=True)}

    @torch.no_grad()
    def reward(self, batch: Batch) -> torch.Tensor:
        """The reward of each transition's next state, (B,), the running statistics left as
        they are."""
        return self.pbe(batch.next_obs, move=False)

    def pbe(self, rep: torch.Tensor, move: bool) -> torch.Tensor:
        """URLB's ``PBE.__call__`` on ``rep`` (B, D), as (B,); ``move``: keep the move of the
        running statistics."""
        d = nearest(distances(rep, rep), self.knn_k)  # (B, k), ascending
        if not self.knn_avg:  # only the k-th nearest
            d = d[:, -1:]
        reward = d.reshape(-1, 1)
        if self.knn_rms:
            stats = (self.dist_mean, self.dist_var, self.dist_count)
            stats = stats if move else tuple(t.clone() for t in stats)
            track_mean_var(reward, *stats)
            reward = reward / stats[0]
        if self.knn_clip >= 0.0:
            reward = torch.maximum(reward - self.knn_clip, torch.zeros_like(reward))
        return torch.log(reward.reshape(d.shape).mean(1) + 1.0)


def build(cfg: RunConfig, obs_dim: int, act_dim: int) -> APT:
    """APT from a run's config (its registry entry names this factory)."""
    return APT(obs_dim, **asdict(cfg.apt))
