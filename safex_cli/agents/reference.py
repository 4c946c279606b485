"""The reference twins of the learners not yet written plain first: the safety model's step,
L2E's and Proto's, with autograd and torch.optim, beside their hand-written paths.

``--set impl=reference`` runs them (and SAC's plain module, ``agents/sac.py``) instead of the
hand-written paths (``impl=auto``, the default). They have the same networks, weights and
interface as the fast paths, so the parity tests (``tests/test_safety.py``,
``tests/test_explore.py``) take one whole step of each from the same state and compare.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from safex_cli.agents.l2e import Disagreement
from safex_cli.agents.proto import Proto, sinkhorn_knopp
from safex_cli.buffer import Batch
from safex_cli.safety.model import SafetyModel


class ReferenceSafetyLearner:
    """The safety model's L2 step with autograd and torch.optim.Adam (``safety.model``'s
    :class:`SafetyLearner` is the hand-written twin)."""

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
        """One step on the (weighted) mean squared error; the predictions made before it, and
        the loss if asked. A batch whose weights are all zero takes no step."""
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


class ReferenceDisagreement(Disagreement):
    """L2E's step with autograd and torch.optim.Adam, on the same five forward models: URLB's
    ``update_disagreement`` (the mean L2 norm of every model's error), then its
    ``compute_intr_reward`` (the unbiased variance of the updated models' predictions, averaged
    over the state dimensions)."""

    def _optimiser(self) -> torch.optim.Adam:
        if self._opt is None:
            self._opt = torch.optim.Adam(self.models.parameters(), lr=self._lr)
        return self._opt

    def update(self, batch: Batch) -> dict[str, torch.Tensor]:
        opt = self._optimiser()
        pred, _ = self.models(torch.cat([batch.obs, batch.action], -1))
        loss = torch.norm(batch.next_obs - pred, dim=-1).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        return {"disagreement_loss": loss.detach()}

    @torch.no_grad()
    def reward(self, batch: Batch) -> torch.Tensor:
        pred, _ = self.models(torch.cat([batch.obs, batch.action], -1))
        return torch.var(pred, dim=0).mean(-1)


class ReferenceProto(Proto):
    """Proto's prototype step with autograd and torch.optim.Adam (URLB's ``update_proto``);
    the queue, the reward and the target's move are :class:`Proto`'s own."""

    def _optimiser(self) -> torch.optim.Adam:
        if self._opt is None:
            params = [
                *self.predictor.parameters(),
                *self.projector.parameters(),
                *self.protos.parameters(),
            ]
            self._opt = torch.optim.Adam(params, lr=self.lr)
        return self._opt

    def _learn(self, obs: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor:
        self._normalise_protos()
        opt = self._optimiser()
        s = F.normalize(self.projector(self.predictor(obs)), dim=1)
        log_p = F.log_softmax(self.protos(s) / self.temperature, dim=1)
        with torch.no_grad():
            t = F.normalize(self.predictor_target(next_obs), dim=1)
            codes = sinkhorn_knopp(self.protos(t) / self.temperature)
        loss = -(codes * log_p).sum(dim=1).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        return loss.detach()
