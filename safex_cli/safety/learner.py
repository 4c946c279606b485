"""The safety model's learning step, the plain way (autograd, torch.optim.Adam): one L2 step on
a batch of states and their labels. ``safety/learner_fast.py`` is the same step with its
gradients written by hand (``impl=auto``, and every pretraining), checked against this one in
``tests/test_safety.py``."""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch

if TYPE_CHECKING:
    from safex_cli.safety.model import SafetyModel


class SafetyLearner:
    """The model and its optimiser: one L2 step per call."""

    def __init__(self, model: SafetyModel, lr: float = 3e-4):
        self.model = model
        self.opt = torch.optim.Adam(model.mlp.parameters(), lr=lr)

    def step(
        self,
        obs: torch.Tensor,
        target: torch.Tensor,
        weight: torch.Tensor | None = None,
        with_loss: bool = False,
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """One step on the (weighted) mean squared error; returns the predictions made before
        it and, if asked, the loss. With ``weight`` all zero (no labelled state in the batch)
        no step is taken."""
        with torch.enable_grad():
            pred = self.model(obs)
            err2 = (pred - target) ** 2
            if weight is None:
                loss = err2.mean()
            else:
                loss = (err2 * weight).sum() / weight.sum().clamp_min(1.0)
            if weight is None or bool(weight.sum() > 0):  # a host sync: the plain way
                self.opt.zero_grad()
                loss.backward()
                self.opt.step()
        return pred.detach(), loss.detach() if with_loss else None

    def state_dict(self) -> dict:
        return {"model": self.model.state_dict(), "opt": self.opt.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.model.load_state_dict(state["model"])
        self.opt.load_state_dict(state["opt"])
