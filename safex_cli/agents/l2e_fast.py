"""L2E's hand-written backend (``impl=auto``): a subclass of the plain module ``agents/l2e.py``
that takes its step with the five forward models as one batched network and a hand-written
backward pass, built for the CPU hot path. The same loss, reward and Adam; its own initial draw
(``ForwardModels``, initialised as ``nn.Linear``), so a run of it and of the plain module start
from different weights. :meth:`FastDisagreement.copy_from` takes the plain module's weights, for
the parity test in ``tests/test_explore.py``.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from safex_cli.agents.l2e import Disagreement
from safex_cli.buffer import Batch
from safex_cli.nets import FusedAdam


class ForwardModels(nn.Module):
    """``n`` one-hidden-layer MLPs on a shared input, as one network with a hand-written backward.

    The models share their input, so their first layers are a single matrix product ``n * hidden``
    wide, whose biases are the last row of its weights (the input gets a column of ones): at
    5 x 1024 the hidden activations are megabytes, and this spares passes over them (a bias copy,
    a bias-gradient sum). The second layers are one batched product over a view of the same
    activations, their weights stored (n, out, hidden) as ``nn.Linear`` stores them: MKL computes
    the weight gradient faster that way round (202 against 316 us, measured once here).
    Initialised as ``nn.Linear``.
    """

    def __init__(self, n: int, in_dim: int, hidden: int, out_dim: int):
        super().__init__()
        self.n, self.hidden = n, hidden
        b1, b2 = 1 / math.sqrt(in_dim), 1 / math.sqrt(hidden)
        self.w1 = nn.Parameter(torch.empty(in_dim + 1, n * hidden).uniform_(-b1, b1))
        self.w2 = nn.Parameter(torch.empty(n, out_dim, hidden).uniform_(-b2, b2))
        self.b2 = nn.Parameter(torch.empty(n, 1, out_dim).uniform_(-b2, b2))

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        """Predictions (n, B, out) for inputs (B, in), and what :meth:`backward` needs."""
        x1 = torch.cat([x, torch.ones(len(x), 1, dtype=x.dtype, device=x.device)], -1)
        h = torch.mm(x1, self.w1).relu_()  # (B, n * hidden): model k's units in block k
        out = torch.baddbmm(self.b2, self._per_model(h), self.w2.transpose(1, 2))
        return out, (x1, h)

    def _per_model(self, t: torch.Tensor) -> torch.Tensor:
        return t.view(len(t), self.n, self.hidden).transpose(0, 1)  # (n, B, hidden), a view

    def backward(self, grad_out: torch.Tensor, cache: tuple[torch.Tensor, torch.Tensor]) -> None:
        """Write the parameter gradients of ``sum(grad_out * out)`` into their ``.grad``."""
        x1, h = cache
        torch.bmm(grad_out.transpose(1, 2), self._per_model(h), out=self.w2.grad)
        torch.sum(grad_out, dim=1, keepdim=True, out=self.b2.grad)
        g = torch.empty_like(h)
        torch.bmm(grad_out, self.w2, out=self._per_model(g))
        torch.ops.aten.threshold_backward.grad_input(g, h, 0.0, grad_input=g)  # ReLU, in place
        torch.mm(x1.T, g, out=self.w1.grad)


class FastDisagreement(Disagreement):
    """:class:`l2e.Disagreement` on :class:`ForwardModels`; the same keyword arguments and the
    plain module's checkpoint layout."""

    BACKEND = None

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.track_loss = True  # off only to measure what computing it costs (bench/)

    def build(self, in_dim: int, out_dim: int, n_models: int, hidden: int) -> None:
        self.models = ForwardModels(n_models, in_dim, hidden, out_dim)

    @torch.no_grad()
    def copy_from(self, plain: Disagreement) -> None:
        """Take the weights of the plain module's ``n`` models (a fresh optimiser's state)."""
        hidden = self.models.hidden
        for k, model in enumerate(plain.ensemble):
            first, second = model[0], model[2]
            cols = slice(hidden * k, hidden * (k + 1))
            self.models.w1[:-1, cols] = first.weight.T
            self.models.w1[-1, cols] = first.bias
            self.models.w2[k] = second.weight
            self.models.b2[k, 0] = second.bias

    def optimiser(self) -> FusedAdam:
        if getattr(self, "_opt", None) is None:  # after .to(device), where the parameters live
            self._opt = FusedAdam(self.learned(), lr=self.lr)
        return self._opt

    @torch.no_grad()
    def update(self, batch: Batch) -> dict[str, torch.Tensor]:
        """URLB's ``update_disagreement``: one step of every model on the mean L2 norm of its
        error. The reward is then :meth:`reward`'s, from the models after the step, as URLB
        takes it."""
        pred, cache = self.models(torch.cat([batch.obs, batch.action], -1))
        opt = self.optimiser()  # first: it allocates the gradients backward writes into
        n, b, _ = pred.shape
        # loss = mean over models and rows of |pred - next_obs|; its gradient per prediction
        err = pred.sub_(batch.next_obs)
        norms = err.norm(dim=-1, keepdim=True)
        metrics = {"disagreement_loss": norms.mean()} if self.track_loss else {}
        grad = err.div_(norms.clamp_min_(1e-12)).mul_(1.0 / (n * b))
        self.models.backward(grad, cache)
        opt.step()
        return metrics

    @torch.no_grad()
    def reward(self, batch: Batch) -> torch.Tensor:
        """URLB's ``compute_intr_reward``: the unbiased variance of the 5 predictions, averaged
        over the state dimensions."""
        pred, _ = self.models(torch.cat([batch.obs, batch.action], -1))
        # torch.var(pred, 0) by hand: torch.var over a leading axis of 5 is slow on the CPU
        return (pred - pred.mean(0)).square_().sum(0).mean(-1).div_(len(pred) - 1)

    def older_layout(self, state: dict) -> dict:
        # its weights were saved as "models", the ForwardModels' own state dict
        return {**state, "module": {f"models.{k}": v for k, v in state["models"].items()}}
