"""A stack of independent MLPs evaluated as one, with a hand-written backward pass.

SAC's update is small matrix products between which autograd's bookkeeping costs as much as the
arithmetic on a CPU. Writing the backward pass of a ReLU MLP by hand (a few lines) removes that
overhead and lets the gradients land straight in preallocated ``.grad`` tensors, which a fused
Adam then consumes. ``n`` models share the input and run as batched matrix products: the twin
critics are ``n = 2``, the actor and the safety model ``n = 1``. The tests check
every gradient against autograd.
"""

from __future__ import annotations

import itertools
import math

import torch
from torch import nn


class BatchedMLP(nn.Module):
    """``n`` MLPs with ReLU hidden layers; weights (n, fan_in, fan_out), biases (n, 1, fan_out)."""

    def __init__(self, n: int, sizes: list[int]):
        super().__init__()
        self.n = n
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in itertools.pairwise(sizes):
            bound = 1 / math.sqrt(fan_in)  # nn.Linear's default initialisation
            w = torch.empty(n, fan_in, fan_out).uniform_(-bound, bound)
            b = torch.empty(n, 1, fan_out).uniform_(-bound, bound)
            self.weights.append(nn.Parameter(w))
            self.biases.append(nn.Parameter(b))

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """Outputs (n, B, out) and the layer inputs the backward pass needs.

        ``x`` is (B, in), shared by the n models, or (n, B, in).
        """
        h = x.unsqueeze(0).expand(self.n, -1, -1) if x.dim() == 2 else x
        inputs = []
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            inputs.append(h)
            h = torch.baddbmm(b, h, w)
            if i < last:
                h.relu_()
        return h, inputs

    def backward(
        self,
        grad_out: torch.Tensor,
        inputs: list[torch.Tensor],
        weight_grads: bool = True,
        input_grad: bool = False,
    ) -> torch.Tensor | None:
        """Backpropagate ``grad_out`` (n, B, out).

        With ``weight_grads`` the parameter gradients are *written* into ``.grad`` (not added).
        With ``input_grad`` the gradient with respect to the input (n, B, in) is returned.
        """
        g = grad_out
        for i in range(len(self.weights) - 1, -1, -1):
            w, b, h = self.weights[i], self.biases[i], inputs[i]
            if weight_grads:
                torch.bmm(h.transpose(1, 2), g, out=w.grad)
                torch.sum(g, dim=1, keepdim=True, out=b.grad)
            if i == 0 and not input_grad:
                return None
            g = torch.bmm(g, w.transpose(1, 2))
            if i > 0:  # ReLU: h is the activated output of the layer below; one fused kernel
                g = torch.ops.aten.threshold_backward(g, h, 0.0)
        return g


class FusedAdam:
    """Adam (Kingma and Ba, 2015) on a fixed list of tensors, as one fused kernel call.

    The same arithmetic as ``torch.optim.Adam(fused=True)``, without its per-step Python
    bookkeeping; its state is plain tensors, so checkpoints load with ``weights_only=True``.
    """

    def __init__(
        self, params: list[torch.Tensor], lr: float, betas=(0.9, 0.999), eps: float = 1e-8
    ):
        self.params = list(params)
        for p in self.params:  # gradients are written in place by the hand-written backward
            if p.grad is None:
                p.grad = torch.zeros_like(p)
        self.grads = [p.grad for p in self.params]
        self.lr, self.betas, self.eps = lr, betas, eps
        self.exp_avg = [torch.zeros_like(p) for p in self.params]
        self.exp_avg_sq = [torch.zeros_like(p) for p in self.params]
        self.steps = [torch.zeros((), dtype=torch.float32, device=p.device) for p in self.params]

    def step(self, skip: torch.Tensor | None = None) -> None:
        """One Adam step on the gradients in ``.grad``.

        ``skip``, a 0-d float tensor that is 1.0 where the step must not be taken (a batch with
        nothing to learn from), leaves the parameters, the moments and the step count as they
        were; it is read on the device, so deciding costs no host synchronisation.
        """
        keep = 1.0 if skip is None else 1.0 - skip
        if skip is None:
            torch._foreach_add_(self.steps, 1.0)
        else:
            torch._foreach_add_(self.steps, [keep] * len(self.steps))
        if torch.compiler.is_compiling():  # the same update, as ops the compiler can fuse
            b1, b2 = self.betas
            for p, g, m, v, t in zip(
                self.params, self.grads, self.exp_avg, self.exp_avg_sq, self.steps, strict=True
            ):
                m.lerp_(g, (1 - b1) * keep)
                v.lerp_(g * g, (1 - b2) * keep)
                t = t.clamp(min=1.0)  # a skipped first step: no bias correction by zero
                denom = (v / (1 - b2**t)).sqrt_().add_(self.eps)
                p.sub_(m / denom * (keep * self.lr / (1 - b1**t)))
            return
        torch._fused_adam_(
            self.params,
            self.grads,
            self.exp_avg,
            self.exp_avg_sq,
            [],
            self.steps,
            lr=self.lr,
            beta1=self.betas[0],
            beta2=self.betas[1],
            weight_decay=0.0,
            eps=self.eps,
            amsgrad=False,
            maximize=False,
            found_inf=skip,
        )

    def state_dict(self) -> dict:
        return {"exp_avg": self.exp_avg, "exp_avg_sq": self.exp_avg_sq, "steps": self.steps}

    def load_state_dict(self, state: dict) -> None:
        for mine, saved in (
            (self.exp_avg, state["exp_avg"]),
            (self.exp_avg_sq, state["exp_avg_sq"]),
            (self.steps, state["steps"]),
        ):
            torch._foreach_copy_(mine, [t.to(m.device) for t, m in zip(saved, mine, strict=True)])
