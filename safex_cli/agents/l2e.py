"""L2E, read as ensemble-disagreement exploration (Pathak, Gandhi and Gupta, 2019, "Self-
Supervised Exploration via Disagreement"), as URLB runs it on states.

Five forward models (state, action) -> next state, one hidden layer of 1024 each, learn on the
agent's batch; the intrinsic reward is the variance of their predictions, averaged over the state
dimensions: large where the models have not yet seen enough to agree. The five models are one
batched network with a hand-written backward pass (``nets.py``), not a Python loop.
"""

from __future__ import annotations

import torch
from torch import nn

from safex_cli.agents.nets import BatchedMLP, FusedAdam
from safex_cli.buffer import Batch


class Disagreement(nn.Module):
    def __init__(
        self, obs_dim: int, act_dim: int, n_models: int = 5, hidden: int = 1024, lr: float = 1e-4
    ):
        super().__init__()
        self.models = BatchedMLP(n_models, [obs_dim + act_dim, hidden, obs_dim])
        self._lr = lr
        self._opt: FusedAdam | None = None

    def _optimiser(self) -> FusedAdam:
        if self._opt is None:  # made after .to(device), on the parameters where they live
            self._opt = FusedAdam(list(self.models.parameters()), lr=self._lr)
        return self._opt

    @torch.no_grad()
    def reward(self, batch: Batch, learn: bool = False) -> torch.Tensor:
        """Variance of the 5 predictions (mean over dimensions); with ``learn``, one MSE step of
        every model on the batch (the reward uses the predictions made before it)."""
        pred, inputs = self.models(torch.cat([batch.obs, batch.action], -1))
        # variance over the models, by hand: torch.var over a leading axis of 5 is slow on CPU
        intrinsic = (pred - pred.mean(0)).square_().mean(0).mean(-1)
        if learn:
            opt = self._optimiser()
            _, b, d = pred.shape
            # each model minimises its own MSE over rows and dimensions: d/dpred of their sum
            grad = (pred - batch.next_obs).mul_(2.0 / (b * d))
            self.models.backward(grad, inputs)
            opt.step()
        return intrinsic

    def state_dict(self, *args, **kwargs) -> dict:
        state = {"models": self.models.state_dict()}
        if self._opt is not None:
            state["opt"] = self._opt.state_dict()
        return state

    def load_state_dict(self, state: dict, strict: bool = True) -> None:
        self.models.load_state_dict(state["models"])
        if "opt" in state:
            self._optimiser().load_state_dict(state["opt"])
