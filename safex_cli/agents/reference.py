"""The reference twins: the same learners written the plain way, with autograd and torch.optim.

``--set impl=reference`` runs them instead of the hand-written path (``impl=auto``, the default,
takes the hand-written one where it exists). They read like CleanRL's ``sac_continuous_action.py``
and have the same networks, weights, noise and interface as the fast path, so the parity tests
(``tests/test_sac.py``, ``tests/test_safety.py``) take one whole step of each from the same
state and compare: a change to a loss can be made here first, without deriving a gradient, and
checked against the fast path once it is derived there. They run on any device; with
``--device cuda`` and ``--compile`` this is the path ``torch.compile`` can take whole.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from safex_cli.agents.l2e import Disagreement
from safex_cli.agents.proto import Proto, sinkhorn_knopp
from safex_cli.agents.sac import LOG_STD_MAX, LOG_STD_MIN, SAC, RewardFn, extrinsic
from safex_cli.buffer import Batch
from safex_cli.safety.model import SafetyModel


class ReferenceSAC(SAC):
    """SAC's update with autograd: critic step, then actor and alpha with the new critic, then
    Polyak averaging (the textbook order, as the fast :class:`SAC`)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        lr = self.cfg.lr
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=lr)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=lr)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=lr)

    def policy(self, obs: torch.Tensor, noise: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Reparameterised tanh-Gaussian actions and their log-probabilities."""
        out = self.actor.mlp(obs)[0][0]
        mean, raw = out.split(self.act_dim, -1)
        lo, hi = LOG_STD_MIN, LOG_STD_MAX
        log_std = lo + 0.5 * (hi - lo) * (torch.tanh(raw) + 1)
        u = mean + log_std.exp() * noise
        s = torch.tanh(u)
        log_prob = torch.distributions.Normal(mean, log_std.exp()).log_prob(u)
        log_prob = (log_prob - torch.log(self.actor.scale * (1 - s.pow(2)) + 1e-6)).sum(-1)
        return s * self.actor.scale + self.actor.center, log_prob

    def q(self, obs: torch.Tensor, action: torch.Tensor, target: bool = False) -> torch.Tensor:
        """Both critics' values, (2, B)."""
        net = self.critic_target if target else self.critic
        return net(torch.cat([obs, action], -1))[0].squeeze(-1)

    def update(
        self,
        batch: Batch,
        reward_fn: RewardFn = extrinsic,
        diagnostics: bool = True,
        noise: torch.Tensor | None = None,
    ) -> dict[str, torch.Tensor] | None:
        n, gamma = batch.obs.shape[0], self.cfg.gamma
        noise = self.update_noise(n) if noise is None else noise
        with torch.no_grad():
            reward = reward_fn(batch)  # a module or the safety model learns inside, by itself
            alpha = self.log_alpha.exp()
            next_action, next_log_prob = self.policy(batch.next_obs, noise[:n])
            next_q = self.q(batch.next_obs, next_action, target=True).min(0).values
            target = reward + gamma * (1 - batch.terminated) * (next_q - alpha * next_log_prob)

        with torch.enable_grad():
            q = self.q(batch.obs, batch.action)
            critic_loss = ((q - target) ** 2).mean(1).sum()  # both critics
            self.critic_opt.zero_grad()
            critic_loss.backward()
            self.critic_opt.step()

            action, log_prob = self.policy(batch.obs, noise[n:])
            min_q = self.q(batch.obs, action).min(0).values
            actor_loss = (alpha * log_prob - min_q).mean()
            self.actor_opt.zero_grad()
            actor_loss.backward()
            self.actor_opt.step()

            alpha_loss = -(self.log_alpha * (log_prob.detach() + self.target_entropy)).mean()
            self.alpha_opt.zero_grad()
            alpha_loss.backward()
            self.alpha_opt.step()

        with torch.no_grad():
            for t, p in zip(self.critic_target.parameters(), self.critic.parameters(), strict=True):
                t.lerp_(p, self.cfg.tau)
            if not diagnostics:
                return None
            g = -(log_prob.detach().mean() + self.target_entropy)  # alpha's gradient
            # the sums scalars.sac_means reads (SAC.update returns the same)
            return {
                "critic_d_q_sq": critic_loss.detach() * 4 / n,
                "actor_neg_min_q": -min_q.detach().mean(),
                "alpha": alpha,
                "alpha_grad_product": alpha * g,
                "alpha_loss": alpha_loss.detach(),  # log(alpha) g, alpha before its step
                "alpha_grad": g,
                "q_sum": q.detach().sum(),
                "reward_sum": reward.sum(),
            }

    def state_dict(self) -> dict:
        state = super().state_dict()
        state["alpha_opt"] = self.alpha_opt.state_dict()
        return state

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        self.alpha_opt.load_state_dict(state["alpha_opt"])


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
