"""The safety model, the plain way (``impl=reference``): its network as ``nn.Linear`` layers and
its learning step by autograd and ``torch.optim.Adam``, one L2 step on a batch of states and
their labels, to be read beside CleanRL's ``SoftQNetwork``. ``safety/learner_fast.py`` is the
same network and step written by hand, subclasses of these (``impl=auto``, and every
pretraining; ``backends.py`` picks them), checked against this one in ``tests/test_safety.py``.

The network is the paper's: two hidden layers of 256 with ReLU and one output (docs/design.md).
Its input is normalised inside it by the training split's statistics, saved with it
(``safety/model.py``'s ``input_spread``), and clipped to [-CLIP, CLIP] as Stable-Baselines3's
``VecNormalize`` clips (docs/methods.md: safex's departure).
"""

from __future__ import annotations

from collections.abc import Mapping

import torch
from torch import nn

CLIP = 10.0  # the bound of a normalised input, in spreads (Stable-Baselines3's clip_obs)


def in_layout(state: Mapping[str, torch.Tensor], batched: bool) -> dict[str, torch.Tensor]:
    """A model's state in the plain layout (``net.<2i>.weight``, (out, in); ``net.<2i>.bias``)
    or, with ``batched``, the backend's (``mlp.weights.<i>``, (1, in, out); ``mlp.biases.<i>``,
    (1, 1, out)), from either: a model file keeps the layout of the backend that pretrained it,
    and either module loads it."""
    out = {}
    for key, t in state.items():
        parts = key.split(".")
        if batched and parts[0] == "net":  # net.<2i>.weight|bias
            kind, i = parts[2], int(parts[1]) // 2
            plural = {"weight": "weights", "bias": "biases"}[kind]
            out[f"mlp.{plural}.{i}"] = t.t()[None] if kind == "weight" else t[None, None]
        elif not batched and parts[0] == "mlp":  # mlp.weights|biases.<i>
            kind, i = {"weights": "weight", "biases": "bias"}[parts[1]], int(parts[2])
            out[f"net.{2 * i}.{kind}"] = t[0].t() if kind == "weight" else t[0, 0]
        else:
            out[key] = t
    return out


class SafetyModel(nn.Module):
    """obs -> predicted safety, with the input normalisation inside."""

    BACKEND = "safex_cli.safety.learner_fast:FastSafetyModel"  # backends.pick
    batched = False  # the layout of its parameters (``in_layout``)

    def __init__(self, obs_dim: int, hidden: int = 256):
        super().__init__()
        self.build(obs_dim, hidden)  # first: its initial weights are the first draws
        self.register_buffer("obs_mean", torch.zeros(obs_dim))
        self.register_buffer("obs_std", torch.ones(obs_dim))

    def build(self, obs_dim: int, hidden: int) -> None:
        self.net = nn.Sequential(
            nn.Linear(obs_dim, hidden),
            nn.ReLU(),
            nn.Linear(hidden, hidden),
            nn.ReLU(),
            nn.Linear(hidden, 1),
        )

    def normalise(self, obs: torch.Tensor) -> torch.Tensor:
        return ((obs - self.obs_mean) / self.obs_std).clamp_(-CLIP, CLIP)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(self.normalise(obs)).squeeze(-1)

    def load_state_dict(self, state: Mapping[str, torch.Tensor], strict: bool = True, assign=False):
        """``nn.Module.load_state_dict`` from either layout (``in_layout``)."""
        return super().load_state_dict(in_layout(state, self.batched), strict, assign)


class SafetyLearner:
    """The model and its optimiser: one L2 step per call."""

    BACKEND = "safex_cli.safety.learner_fast:FastSafetyLearner"  # backends.pick

    def __init__(self, model: SafetyModel, lr: float = 3e-4):
        self.model = model
        self.opt = torch.optim.Adam(model.parameters(), lr=lr)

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
        opt = state["opt"]
        layers = sum(key.startswith("mlp.weights.") for key in state["model"])
        if layers and not self.model.batched:  # saved when this model had the batched layout
            opt = _adam_from_batched(opt, layers)
        self.opt.load_state_dict(opt)


def _adam_from_batched(opt: dict, layers: int) -> dict:
    """Adam's state saved by this learner when its model had the backend's layout (a run
    checkpoint of an older safex), on this model's: the parameters ``w0, w1, .., b0, b1, ..``
    become ``w0, b0, w1, b1, ..``, each moment reshaped as its parameter is (``in_layout``)."""
    old, state = opt["state"], {}
    for j in range(2 * layers):
        layer, bias = divmod(j, 2)
        saved = old.get(bias * layers + layer)
        if saved is None:  # no step taken yet
            continue
        state[j] = {
            k: (v[0, 0] if bias else v[0].t()) if torch.is_tensor(v) and v.dim() == 3 else v
            for k, v in saved.items()
        }
    return {"state": state, "param_groups": opt["param_groups"]}
