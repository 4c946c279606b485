"""Proto (Yarats, Fergus, Lazaric and Pinto, 2021, "Reinforcement Learning with Prototypical
Representations"), on states, as URLB's ``agent/proto.py`` runs it.

States are embedded by a linear predictor (128) with an EMA target. The online side projects the
embedding (128-512-128) and scores it against 512 L2-normalised prototypes; it learns to predict,
for each state, the Sinkhorn-Knopp codes of ``normalize(predictor_target(s'))`` (no target
projector), a swapped-prediction loss with temperature 0.1. After that step the batch's next
states are embedded with the *online* predictor, each prototype sends one of them into a FIFO
queue of 2048 embeddings, and the intrinsic reward of a state is the distance from its embedding
to the 3rd nearest queue entry: a k-NN estimate of state-visitation entropy. Last, the target
predictor moves towards the online one.

One departure, on purpose: a state is never scored against the copies of itself that its own
batch just queued (``exclude_own_copies``). URLB's batch of 1024 gives a state on average half a
copy in the queue; at safex's batch of 256 it has two, so a state chosen by 3 or more
prototypes is its own 3rd nearest neighbour and gets a reward of exactly 0, set by sampling
counts rather than novelty (about a fifth of the rewards on real Hopper states;
``bench/proto_zeros.py``).
"""

from __future__ import annotations

import copy

import torch
import torch.nn.functional as F
from torch import nn

from safex_cli.buffer import Batch
from safex_cli.nets import FusedAdam, weight_init


def sinkhorn_knopp(scores: torch.Tensor, iterations: int = 3) -> torch.Tensor:
    """Soft assignment codes (B, K) from scores (B, K): rows sum to 1, columns equalised."""
    q = torch.exp(scores - scores.max()).T  # (K, B)
    q /= q.sum()
    k, b = q.shape
    for _ in range(iterations):
        q *= (1.0 / k) / q.sum(dim=1, keepdim=True)
        q *= (1.0 / b) / q.sum(dim=0, keepdim=True)
    return (q / q.sum(dim=0, keepdim=True)).T


def kth_largest(x: torch.Tensor, k: int, chunk: int = 64) -> torch.Tensor:
    """The k-th largest value of each row of ``x`` (B, N), repeats counted, as ``topk`` gives it.

    ``topk`` over 2048 columns is slow on the CPU. A row's k largest values are always found
    among the entries of its k chunks with the largest maxima (a chunk left out has a maximum no
    larger than k chosen entries), so ``topk`` need only run over the chunk maxima and then over
    those k chunks: about twice as fast.
    """
    b, n = x.shape
    if n % chunk or n // chunk <= k:
        return x.topk(k, dim=1, sorted=False).values.amin(1)
    chunks = x.view(b, n // chunk, chunk)
    best = chunks.amax(2).topk(k, dim=1, sorted=False).indices  # (B, k)
    candidates = chunks.gather(1, best.unsqueeze(-1).expand(b, k, chunk)).view(b, k * chunk)
    return candidates.topk(k, dim=1, sorted=False).values.amin(1)


class Proto(nn.Module):
    """URLB's Proto; the keyword arguments are :class:`ProtoConfig`'s fields."""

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
        self.track_loss = True  # off only to measure what computing it costs (bench/)
        self._opt: FusedAdam | None = None
        self.generator: torch.Generator | None = None  # its own draws (streams.py)

    def _optimiser(self) -> FusedAdam:
        if self._opt is None:  # made after .to(device), on the parameters where they live
            params = [
                *self.predictor.parameters(),
                *self.projector.parameters(),
                *self.protos.parameters(),
            ]
            self._opt = FusedAdam(params, lr=self.lr)
        return self._opt

    @torch.no_grad()
    def _normalise_protos(self) -> None:
        self.protos.weight.copy_(F.normalize(self.protos.weight, dim=1))

    @torch.no_grad()
    def _learn(self, obs: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor | None:
        """URLB's ``update_proto``: the online network predicts, from each state, the codes that
        the target predictor assigns to the next state.

        The loss is ``-mean_b sum_k codes * log_softmax(protos(normalize(projector(predictor(
        obs)))) / T)`` with ``codes = sinkhorn(protos(normalize(predictor_target(next_obs))) /
        T)``; its backward pass is written out below (no autograd), gradients straight into the
        optimiser's buffers. Returns the loss (None when ``track_loss`` is off).
        """
        self._normalise_protos()
        opt = self._optimiser()
        (wp, bp, w1, b1, w2, b2, protos) = opt.params  # in _optimiser's order
        (dwp, dbp, dw1, db1, dw2, db2, dprotos) = opt.grads
        e = torch.addmm(bp, obs, wp.T)
        h = torch.addmm(b1, e, w1.T).relu_()
        u = torch.addmm(b2, h, w2.T)
        norm = u.norm(dim=1, keepdim=True).clamp_min_(1e-12)  # as F.normalize
        s = u / norm
        logits = s @ protos.T / self.temperature
        p = torch.softmax(logits, dim=1)
        t = F.normalize(self.predictor_target(next_obs), dim=1)
        codes = sinkhorn_knopp(t @ protos.T / self.temperature)
        loss = None
        if self.track_loss:
            log_p = torch.log_softmax(logits, 1)
            loss = -torch.dot(codes.view(-1), log_p.view(-1)) / len(obs)
        # rows of codes sum to 1, so d loss / d logits = (softmax - codes) / B
        d_scores = (p - codes).mul_(1.0 / (self.temperature * len(obs)))
        torch.mm(d_scores.T, s, out=dprotos)
        d_s = d_scores @ protos
        d_u = (d_s - s * (s * d_s).sum(1, keepdim=True)).div_(norm)  # through the normalisation
        torch.mm(d_u.T, h, out=dw2)
        torch.sum(d_u, 0, out=db2)
        d_h = torch.ops.aten.threshold_backward(d_u @ w2, h, 0.0)  # through the ReLU
        torch.mm(d_h.T, e, out=dw1)
        torch.sum(d_h, 0, out=db1)
        d_e = d_h @ w1
        torch.mm(d_e.T, obs, out=dwp)
        torch.sum(d_e, 0, out=dbp)
        opt.step()
        return loss

    def update(self, batch: Batch) -> dict[str, torch.Tensor]:
        """URLB's ``update_proto`` and the ``compute_intr_reward`` of its update, in URLB's
        order: the prototype step, then one candidate per prototype joins the queue, the reward
        is taken, and last the target predictor moves towards the online one."""
        loss = self._learn(batch.obs, batch.next_obs)
        metrics = {"reward": self._enqueue_and_score(batch.next_obs)}
        if loss is not None:
            metrics["repr_loss"] = loss
        return metrics

    @torch.no_grad()
    def reward(self, batch: Batch) -> torch.Tensor:
        """URLB's ``compute_intr_reward`` outside an update: distance of each next state's
        online embedding to its k-th nearest queue entry, the queue left as it is."""
        self._normalise_protos()  # as URLB: a no-op but for the last bits of the weights
        z = F.normalize(self.predictor(batch.next_obs), dim=1)
        return self._kth_distance(self._closeness(z))

    @torch.no_grad()
    def _enqueue_and_score(self, next_obs: torch.Tensor) -> torch.Tensor:
        self._normalise_protos()
        z = F.normalize(self.predictor(next_obs), dim=1)
        # each prototype picks a state with probability softmax over the batch: sampled by
        # inverting the CDF (one uniform per prototype, not one random number per entry)
        cdf = F.softmax(self.protos(z).T, dim=1).cumsum_(1)  # (K, B)
        u = torch.rand(len(cdf), 1, device=cdf.device, generator=self.generator)
        u *= cdf[:, -1:]
        candidates = torch.searchsorted(cdf, u).squeeze(1).clamp_(max=len(z) - 1)
        k = len(candidates)
        ptr = self.queue_ptr
        self.queue[ptr : ptr + k] = z[candidates]
        self.queue_ptr = (ptr + k) % len(self.queue)
        closeness = self._closeness(z)
        if self.exclude_own_copies:
            # queue slot ptr + j holds a copy of batch row candidates[j]: not its neighbour
            slots = torch.arange(ptr, ptr + k, device=z.device)
            closeness[candidates, slots] = float("-inf")
        reward = self._kth_distance(closeness)
        torch._foreach_lerp_(
            list(self.predictor_target.parameters()),
            list(self.predictor.parameters()),
            self.target_tau,
        )
        return reward

    def _closeness(self, z: torch.Tensor) -> torch.Tensor:
        # |z - q|^2 = 1 + |q|^2 - 2 z.q as |z| = 1, so the k nearest entries are the k largest
        # 2 z.q - |q|^2: one product, no (B, queue) distance matrix (entries not yet filled are 0)
        return torch.addmm(self.queue.square().sum(1).neg_(), z, self.queue.T, alpha=2.0)

    def _kth_distance(self, closeness: torch.Tensor) -> torch.Tensor:
        kth = kth_largest(closeness, self.topk)  # of the k-th nearest entry
        return (1.0 - kth).clamp_(min=0.0).sqrt_()

    def state_dict(self, *args, **kwargs) -> dict:
        state = {"nets": super().state_dict(), "queue_ptr": self.queue_ptr}
        if self._opt is not None:
            state["opt"] = self._opt.state_dict()
        return state

    def load_state_dict(self, state: dict, strict: bool = True) -> None:
        super().load_state_dict(state["nets"])
        self.queue_ptr = int(state["queue_ptr"])
        if "opt" in state:
            self._optimiser().load_state_dict(state["opt"])
