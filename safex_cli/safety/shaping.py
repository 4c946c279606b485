"""The reward transform ``r' = r * (1 + alpha * safety(s))`` and its alpha schedule.

That is the paper's form (``shaping.form = paper``, the default). It assumes positive rewards:
with a negative ``r`` it lowers the reward of the states the model calls safe. The sign-aware
form (``shaping.form = sign_aware``), ``r' = r + alpha * safety(s) * |r|``, is the same for
``r >= 0`` (up to rounding) and raises a negative reward in safe states instead.

Alpha falls linearly from ``shaping.alpha_start`` (1 by default) to 0 over the exploration
phase's episodes and is 0 in the task phase. On each batch, before the agent's update, the
safety model first takes one L2 step on the batch's labelled states (those of finished episodes),
so that it keeps learning from the agent's own experience on the very batches the agent learns
from (:meth:`SafetyShaping.predict`); its prediction, made before that step, then shapes the
batch's reward (:meth:`SafetyShaping.shape`). ``rewards.Rewards.step`` calls the two.
"""

from __future__ import annotations

import torch

from safex_cli.buffer import Batch
from safex_cli.config import SHAPING_FORMS
from safex_cli.safety.learner import SafetyLearner


def alpha_at(episode: int, episodes_per_phase: int, start: float = 1.0) -> float:
    """Safety coefficient of an episode: ``start`` at the first, linearly to 0 at the phase
    switch."""
    if episode >= episodes_per_phase:
        return 0.0
    return start * (1.0 - episode / episodes_per_phase)


def shape(reward: torch.Tensor, alpha: torch.Tensor, safety: torch.Tensor) -> torch.Tensor:
    """``r * (1 + alpha * safety)``, elementwise; alpha is a 0-d tensor (no host sync)."""
    return reward * (1.0 + alpha * safety)


def shape_sign_aware(
    reward: torch.Tensor, alpha: torch.Tensor, safety: torch.Tensor
) -> torch.Tensor:
    """``r + alpha * safety * |r|``: a safe state's reward raised whatever its sign."""
    return reward + alpha * safety * reward.abs()


FORMS = {"paper": shape, "sign_aware": shape_sign_aware}  # config.SHAPING_FORMS, computed
assert FORMS.keys() == SHAPING_FORMS.keys()


class SafetyShaping:
    """The safety side of a batch's reward: the model's step on the batch (unless frozen) and
    its prediction for the batch's states (made before the step, as the paper says), then the
    base reward shaped by it."""

    def __init__(
        self,
        learner: SafetyLearner,
        alpha: torch.Tensor,
        learn: bool = True,
        stats: torch.Tensor | None = None,
        clip: tuple[float, float] | None = None,
        final_states: bool = False,
        form: str = "paper",
    ):
        """``stats``, if given, gets (loss, summed prediction) added per call, on the device
        (``scalars.safety_row``); ``clip``, if given, bounds the prediction that shapes the
        reward (``shaping.clip``: the pretraining labels' range), not the one the model learns
        from or the statistics. ``final_states`` (the ``formula`` reading of the final
        observation): the model also learns the batch's ``next_obs`` that ended a terminated
        episode, with their label ``next_safety``, in the same step. ``form``: the transform
        (``FORMS``), the paper's by default."""
        self.learner, self.alpha, self.learn = learner, alpha, learn
        self.stats, self.clip, self.final_states = stats, clip, final_states
        self.transform = FORMS[form]
        self._slots = None if stats is None else list(stats.unbind())  # views into stats

    def predict(self, batch: Batch) -> torch.Tensor:
        """The model's prediction for the batch's states, (B,), then its step on the batch."""
        with_loss = self.stats is not None
        if self.learn:
            obs, target, weight = batch.obs, batch.safety, batch.labelled
            if self.final_states:  # and the states that ended terminated episodes
                obs = torch.cat([obs, batch.next_obs])
                target = torch.cat([target, batch.next_safety])
                weight = torch.cat([weight, batch.terminated * batch.labelled])
            pred, loss = self.learner.step(obs, target, weight, with_loss)
            pred = pred[: len(batch.obs)]  # the batch's own states shape its reward
            if self.stats is not None:
                torch._foreach_add_(self._slots, [loss, pred.sum()])
        else:  # the pretrained model, frozen
            with torch.no_grad():
                pred = self.learner.model(batch.obs)
            if self.stats is not None:
                self.stats[1:].add_(pred.sum())
        return pred

    def shape(self, reward: torch.Tensor, pred: torch.Tensor) -> torch.Tensor:
        """The base ``reward`` (B,) shaped by :meth:`predict`'s ``pred``, clipped if asked."""
        if self.clip is not None:
            pred = pred.clamp(*self.clip)
        return self.transform(reward, self.alpha, pred)

    def __call__(self, batch: Batch) -> torch.Tensor:
        """The environment's reward shaped, the model learning on the batch."""
        return self.shape(batch.reward, self.predict(batch))
