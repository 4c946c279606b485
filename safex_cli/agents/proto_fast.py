"""Proto's hand-written backend (``impl=auto``): the step of ``agents/proto.py``, in the same
order and with the same draws, built for the CPU hot path.

Three things are rewritten: the prototype step's backward pass, by hand into a fused Adam's
gradient buffers (no autograd graph); the distances to the queue, as one product (``|z - q|^2 =
1 + |q|^2 - 2 z.q`` for a unit ``z``), not a (batch, queue, dim) difference tensor; and the k-th
nearest of them by :func:`kth_largest` rather than ``topk`` over all 2048 columns.
``tests/test_explore.py`` checks it and the plain module against URLB's step.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from safex_cli.agents.proto import Proto, sinkhorn_knopp
from safex_cli.nets import FusedAdam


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


class FastProto(Proto):
    """:class:`Proto` with the hand-written step; the plain module's checkpoint layout."""

    BACKEND = None

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.track_loss = True  # off only to measure what computing it costs (bench/)

    def optimiser(self) -> FusedAdam:
        if getattr(self, "_opt", None) is None:  # after .to(device), where the parameters live
            self._opt = FusedAdam(self.learned(), lr=self.lr)
        return self._opt

    @torch.no_grad()
    def update_proto(self, obs: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor | None:
        """The loss is ``-mean_b sum_k codes * log_softmax(protos(normalize(projector(predictor(
        obs)))) / T)`` with ``codes = sinkhorn(protos(normalize(predictor_target(next_obs))) /
        T)``; its backward pass is written out below, gradients straight into the optimiser's
        buffers. Returns the loss (None when ``track_loss`` is off)."""
        self.normalize_protos()
        opt = self.optimiser()
        (wp, bp, w1, b1, w2, b2, protos) = opt.params  # in learned()'s order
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

    @torch.no_grad()
    def soft_update_target(self) -> None:
        torch._foreach_lerp_(
            list(self.predictor_target.parameters()),
            list(self.predictor.parameters()),
            self.target_tau,
        )

    def kth_nearest_distance(
        self, z: torch.Tensor, own: tuple[torch.Tensor, torch.Tensor] | None = None
    ) -> torch.Tensor:
        # |z - q|^2 = 1 + |q|^2 - 2 z.q as |z| = 1, so the k nearest entries are the k largest
        # 2 z.q - |q|^2: one product, no (B, queue) distance matrix (entries not yet filled are 0)
        closeness = torch.addmm(self.queue.square().sum(1).neg_(), z, self.queue.T, alpha=2.0)
        if own is not None:
            closeness[own] = float("-inf")
        kth = kth_largest(closeness, self.topk)
        return (1.0 - kth).clamp_(min=0.0).sqrt_()

    def older_layout(self, state: dict) -> dict:
        return {**state, "module": state["nets"]}  # its weights were saved as "nets"
