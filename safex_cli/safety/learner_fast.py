"""The safety model's hand-written backend (``impl=auto``, and every pretraining): the network
and step of ``safety/learner.py``, the MLP as one ``nets.BatchedMLP`` and the step's gradients
written by hand into a fused Adam (no autograd, no host synchronisation, not even to skip a
batch with no labelled state), so that learning alongside the agent stays cheap. Model files
are saved in this layout; the plain module loads them as they are (``learner.in_layout``)."""

from __future__ import annotations

import torch

from safex_cli.nets import BatchedMLP, FusedAdam
from safex_cli.safety.learner import SafetyLearner, SafetyModel


class FastSafetyModel(SafetyModel):
    """:class:`SafetyModel` on a :class:`BatchedMLP` of one network (weights (1, in, out)),
    whose backward pass :class:`FastSafetyLearner` calls."""

    BACKEND = None
    batched = True

    def build(self, obs_dim: int, hidden: int) -> None:
        self.mlp = BatchedMLP(1, [obs_dim, hidden, hidden, 1])

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.mlp(self.normalise(obs))[0][0, :, 0]


class FastSafetyLearner(SafetyLearner):
    """:class:`learner.SafetyLearner` with a fused optimiser and a hand-written step."""

    BACKEND = None

    def __init__(self, model: FastSafetyModel, lr: float = 3e-4):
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
