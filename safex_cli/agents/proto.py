"""Proto (Yarats, Fergus, Lazaric and Pinto, 2021, "Reinforcement Learning with Prototypical
Representations"), on states, the plain module (``impl=reference``): autograd and torch.optim,
written to be read beside URLB's ``agent/proto.py`` (its names: ``predictor``, ``projector``,
``protos``, ``normalize_protos``, ``update_proto``, ``compute_intr_reward``).

States are embedded by a linear predictor (128) with an EMA target. The online side projects the
embedding (128-512-128) and scores it against 512 L2-normalised prototypes; it learns to predict,
for each state, the Sinkhorn-Knopp codes of ``normalize(predictor_target(s'))`` (no target
projector), a swapped-prediction loss with temperature 0.1. After that step the batch's next
states are embedded with the *online* predictor, each prototype sends one of them into a FIFO
queue of 2048 embeddings, and the intrinsic reward of a state is the distance from its embedding
to the 3rd nearest queue entry: a k-NN estimate of state-visitation entropy. Last, the target
predictor moves towards the online one. ``agents/proto_fast.py`` is the same step written by
hand for the CPU (``impl=auto``, the default), a subclass of this one; ``tests/test_explore.py``
checks both against URLB's step.

Departures from URLB:
- a state is never scored against the copies of itself that its own batch just queued
  (``exclude_own_copies``, on purpose). URLB's batch of 1024 gives a state on average half a copy
  in the queue; at safex's batch of 256 it has two, so a state chosen by 3 or more prototypes is
  its own 3rd nearest neighbour and gets a reward of exactly 0, set by sampling counts rather
  than novelty (about a fifth of the rewards on real Hopper states; ``bench/proto_zeros.py``);
- each prototype's candidate is drawn by inverting the CDF of its softmax over the batch with one
  uniform from the run's own stream (``generator``, ``streams.py``), not ``Categorical.sample``:
  the same distribution, one draw per prototype, identical in both implementations;
- the predictor's target moves inside the module's ``update``, right after the reward (URLB moves
  it after the critic and actor steps, which never read it: the same numbers);
- the reward outside a learning step (an episode's statistics) leaves the queue as it is; URLB
  has no such call.
"""

from __future__ import annotations

import copy
from dataclasses import asdict
from typing import TYPE_CHECKING

import torch
import torch.nn.functional as F
from torch import nn

from safex_cli.agents.base import PlainModule
from safex_cli.agents.shared import distances, nearest, weight_init
from safex_cli.backends import pick
from safex_cli.buffer import Batch

if TYPE_CHECKING:
    from safex_cli.config import RunConfig


def sinkhorn_knopp(scores: torch.Tensor, iterations: int = 3) -> torch.Tensor:
    """Soft assignment codes (B, K) from scores (B, K): rows sum to 1, columns equalised."""
    q = torch.exp(scores - scores.max()).T  # (K, B)
    q /= q.sum()
    k, b = q.shape
    for _ in range(iterations):
        q *= (1.0 / k) / q.sum(dim=1, keepdim=True)
        q *= (1.0 / b) / q.sum(dim=0, keepdim=True)
    return (q / q.sum(dim=0, keepdim=True)).T


class Proto(PlainModule):
    """URLB's Proto; the keyword arguments are :class:`config.ProtoConfig`'s fields."""

    BACKEND = "safex_cli.agents.proto_fast:FastProto"
    metrics = ("repr_loss",)  # the swapped-prediction loss of the step, as URLB logs it

    def __init__(
        self,
        obs_dim: int,
        pred_dim: int = 128,
        proj_hidden: int = 512,
        num_protos: int = 512,
        queue_size: int = 2048,
        topk: int = 3,
        temperature: float = 0.1,
        target_tau: float = 0.05,
        lr: float = 1e-4,
        exclude_own_copies: bool = True,
    ):
        super().__init__()
        self.predictor = nn.Linear(obs_dim, pred_dim)
        self.projector = nn.Sequential(
            nn.Linear(pred_dim, proj_hidden), nn.ReLU(), nn.Linear(proj_hidden, pred_dim)
        )
        self.protos = nn.Linear(pred_dim, num_protos, bias=False)
        self.apply(weight_init)
        self.predictor_target = copy.deepcopy(self.predictor).requires_grad_(False)
        self.register_buffer("queue", torch.zeros(queue_size, pred_dim))
        self.queue_ptr = 0
        self.topk, self.temperature, self.target_tau, self.lr = topk, temperature, target_tau, lr
        self.exclude_own_copies = exclude_own_copies
        self.generator: torch.Generator | None = None  # its own draws (streams.py)

    def learned(self) -> list[nn.Parameter]:
        return [
            *self.predictor.parameters(),
            *self.projector.parameters(),
            *self.protos.parameters(),
        ]

    @torch.no_grad()
    def normalize_protos(self) -> None:
        self.protos.weight.copy_(F.normalize(self.protos.weight, dim=1))

    def update(self, batch: Batch) -> dict[str, torch.Tensor]:
        """URLB's ``update_proto``, then the ``compute_intr_reward`` of its update (which queues
        the batch's candidates), then the target predictor's move."""
        loss = self.update_proto(batch.obs, batch.next_obs)
        reward = self.compute_intr_reward(batch.next_obs)
        self.soft_update_target()
        metrics = {"reward": reward}
        if loss is not None:
            metrics["repr_loss"] = loss
        return metrics

    @torch.no_grad()
    def soft_update_target(self) -> None:
        """URLB's ``utils.soft_update_params(predictor, predictor_target, tau)``."""
        tau = self.target_tau
        for target, online in zip(
            self.predictor_target.parameters(), self.predictor.parameters(), strict=True
        ):
            target.copy_(tau * online + (1 - tau) * target)

    def update_proto(self, obs: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor | None:
        """The online network predicts, from each state, the codes that the target predictor
        assigns to the next state. Returns the loss."""
        self.normalize_protos()
        s = F.normalize(self.projector(self.predictor(obs)), dim=1)
        log_p_s = F.log_softmax(self.protos(s) / self.temperature, dim=1)
        with torch.no_grad():
            t = F.normalize(self.predictor_target(next_obs), dim=1)
            q_t = sinkhorn_knopp(self.protos(t) / self.temperature)
        loss = -(q_t * log_p_s).sum(dim=1).mean()
        opt = self.optimiser()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        return loss.detach()

    @torch.no_grad()
    def compute_intr_reward(self, next_obs: torch.Tensor) -> torch.Tensor:
        """Each prototype queues one of the batch's states; the reward of each is its distance
        to the k-th nearest queue entry."""
        self.normalize_protos()
        z = F.normalize(self.predictor(next_obs), dim=1)
        candidates = self.sample_candidates(z)
        ptr, k = self.queue_ptr, len(candidates)
        self.queue[ptr : ptr + k] = z[candidates]
        self.queue_ptr = (ptr + k) % len(self.queue)
        own = (candidates, torch.arange(ptr, ptr + k, device=z.device))
        return self.kth_nearest_distance(z, own if self.exclude_own_copies else None)

    @torch.no_grad()
    def reward(self, batch: Batch) -> torch.Tensor:
        """The reward outside an update: the queue is left as it is."""
        self.normalize_protos()  # as URLB: a no-op but for the last bits of the weights
        z = F.normalize(self.predictor(batch.next_obs), dim=1)
        return self.kth_nearest_distance(z)

    def sample_candidates(self, z: torch.Tensor) -> torch.Tensor:
        """For each prototype, a batch row drawn with probability softmax over the batch of its
        scores: by inverting the CDF, one uniform per prototype."""
        cdf = F.softmax(self.protos(z).T, dim=1).cumsum_(1)  # (K, B)
        u = torch.rand(len(cdf), 1, device=cdf.device, generator=self.generator)
        u *= cdf[:, -1:]
        return torch.searchsorted(cdf, u).squeeze(1).clamp_(max=len(z) - 1)

    def kth_nearest_distance(
        self, z: torch.Tensor, own: tuple[torch.Tensor, torch.Tensor] | None = None
    ) -> torch.Tensor:
        """Each row's distance to its k-th nearest queue entry; ``own``: (rows, queue slots) of
        the batch's own copies, which are no neighbours of theirs."""
        z_to_q = distances(z, self.queue)  # URLB's norm(z[:, None] - queue[None], dim=2)
        if own is not None:
            z_to_q[own] = float("inf")
        return nearest(z_to_q, self.topk)[:, -1]

    def state_dict(self, *args, **kwargs) -> dict:
        return {**super().state_dict(), "queue_ptr": self.queue_ptr}

    def load_state_dict(self, state: dict, strict: bool = True) -> None:
        super().load_state_dict(state, strict=strict)
        self.queue_ptr = int(state["queue_ptr"])


def build(cfg: RunConfig, obs_dim: int, act_dim: int) -> Proto:
    """Proto from a run's config (its registry entry names this factory): the plain module
    with ``impl=reference``, else its backend."""
    return pick(Proto, cfg.impl)(obs_dim, **asdict(cfg.proto))
