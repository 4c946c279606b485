"""The safety model's hand-written step (``impl=auto``, and every pretraining): the step of
``safety/model.py``'s :class:`SafetyLearner` with its gradients written by hand into a fused
Adam (no autograd, no host synchronisation, not even to skip a batch with no labelled state), so
that learning alongside the agent stays cheap."""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch

from safex_cli.nets import FusedAdam
from safex_cli.safety.learner import SafetyLearner

if TYPE_CHECKING:
    from safex_cli.safety.model import SafetyModel


class FastSafetyLearner(SafetyLearner):
    """:class:`learner.SafetyLearner` with a fused optimiser and a hand-written step."""

    def __init__(self, model: SafetyModel, lr: float = 3e-4):
        self.model = model
        self.opt = FusedAdam(list(model.mlp.parameters()), lr=lr)

    @torch.no_grad()
    def step(
        self,
        obs: torch.Tensor,
        target: torch.Tensor,
        weight: torch.Tensor | None = None,
        with_loss: bool = False,
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        # SafetyLearner.step, its gradient by hand; a batch of no labelled state takes no step
        # by a flag inside the fused Adam, not by a host sync
        out, inputs = self.model.mlp(self.model.normalise(obs))
        pred = out[0, :, 0]
        err = pred - target
        skip = None
        if weight is None:
            grad = err * (2.0 / len(obs))
            loss = err.square().mean() if with_loss else None
        else:
            total = weight.sum()
            skip = (total == 0).float()  # no labelled state: no step (Adam would coast on)
            denom = total.clamp_min(1.0)
            grad = (err * weight).mul_(2.0).div_(denom)
            loss = torch.dot(err, grad) * 0.5 if with_loss else None  # sum(w err^2) / denom
        self.model.mlp.backward(grad.view(1, -1, 1), inputs)
        self.opt.step(skip)
        return pred, loss
