"""Soft Actor-Critic (Haarnoja et al., 2018), the plain module (``impl=reference``): autograd and
torch.optim, written to be read beside CleanRL's ``sac_continuous_action.py`` (its names:
``SoftQNetwork``, ``fc_mean``, ``fc_logstd``, ``qf1``, ``q_optimizer``, ``a_optimizer``).

The update takes a batch and its rewards, so intrinsic rewards (Proto, L2E, RND, ICM) and the
safety transform, computed before it, plug in without touching it. The textbook order: the
critics regress on the soft Bellman target, then the actor and the entropy coefficient step with
the updated critics, then Polyak averaging. ``agents/sac_fast.py`` is the same update written by
hand for the CPU (``impl=auto``, the default), a subclass of this one (``backends.py`` picks
it); ``tests/test_sac.py`` checks one against the other.

Departures from CleanRL, each the SAC paper's or safex's interface: an update every step with
the actor and alpha stepped every time (CleanRL's ``policy_frequency`` delays them) and no
delayed target (``target_network_frequency`` 1); alpha's loss is ``-log(alpha) (log pi + H)`` on
the log-probabilities of the actor's own step (the SAC paper's J(alpha) and Stable-Baselines3's,
not CleanRL's ``-alpha (...)`` on a fresh sample); the rewards and the action noise come in from
outside (the reward side of the run, ``rewards.py``, takes its own step first, as URLB's agents
call ``update_proto`` before the actor-critic; the noise is drawn from the run's streams, where
``torch.compile`` does not take it), and the update returns what CleanRL logs, by the names of
``scalars.SAC_TAGS``.
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from safex_cli.buffer import Batch
from safex_cli.config import SACConfig
from safex_cli.errors import SafexError
from safex_cli.scalars import SAC_TAGS

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0
# the layout of an agent's checkpoint: its NETS' and OPTIMIZERS' state dicts by name, log_alpha;
# 0 (no "format"), the layout before it was numbered, is the same
CHECKPOINT_FORMAT = 1


class SoftQNetwork(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int, hidden: int):
        super().__init__()
        self.fc1 = nn.Linear(obs_dim + act_dim, hidden)
        self.fc2 = nn.Linear(hidden, hidden)
        self.fc3 = nn.Linear(hidden, 1)

    def forward(self, x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        x = torch.cat([x, a], 1)
        x = F.relu(self.fc1(x))
        x = F.relu(self.fc2(x))
        return self.fc3(x).squeeze(-1)


class Actor(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int, hidden: int, low: np.ndarray, high: np.ndarray):
        super().__init__()
        self.fc1 = nn.Linear(obs_dim, hidden)
        self.fc2 = nn.Linear(hidden, hidden)
        self.fc_mean = nn.Linear(hidden, act_dim)
        self.fc_logstd = nn.Linear(hidden, act_dim)
        scale, bias = (high - low) / 2.0, (high + low) / 2.0
        self.register_buffer("action_scale", torch.as_tensor(scale, dtype=torch.float32))
        self.register_buffer("action_bias", torch.as_tensor(bias, dtype=torch.float32))

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = F.relu(self.fc1(x))
        x = F.relu(self.fc2(x))
        mean = self.fc_mean(x)
        log_std = torch.tanh(self.fc_logstd(x))
        log_std = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (log_std + 1)
        return mean, log_std

    def get_action(self, x: torch.Tensor, noise: torch.Tensor):
        """A reparameterised action (``noise``: standard normal), its log-probability under the
        squashed Gaussian, and the deterministic action."""
        mean, log_std = self(x)
        std = log_std.exp()
        x_t = mean + std * noise  # rsample, with the noise given
        y_t = torch.tanh(x_t)
        action = y_t * self.action_scale + self.action_bias
        log_prob = torch.distributions.Normal(mean, std).log_prob(x_t)
        log_prob = log_prob - torch.log(self.action_scale * (1 - y_t.pow(2)) + 1e-6)
        mean = torch.tanh(mean) * self.action_scale + self.action_bias
        return action, log_prob.sum(1), mean


class SAC:
    """The agent: actor, twin Q-networks and their targets, learned entropy coefficient; the
    root of its backend (``BACKEND``), which builds its own networks (:meth:`build`) and takes
    the same step with them."""

    BACKEND = "safex_cli.agents.sac_fast:FastSAC"
    #: what :meth:`update` returns, by name, summed per update for the scalars (``tags``)
    STATS: tuple[str, ...] = SAC_TAGS
    #: the checkpoint's parts, by attribute name
    NETS: tuple[str, ...] = ("actor", "qf1", "qf2", "qf1_target", "qf2_target")
    OPTIMIZERS: tuple[str, ...] = ("q_optimizer", "actor_optimizer", "a_optimizer")

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        low: np.ndarray,
        high: np.ndarray,
        cfg: SACConfig | None = None,
        device: str = "cpu",
        batch_size: int = 256,
    ):
        """``batch_size``: the largest batch :meth:`update` will get (its noise is preallocated)."""
        self.cfg = cfg or SACConfig()
        self.device = torch.device(device)
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.target_entropy = -float(act_dim)
        self.log_alpha = torch.full(
            (), math.log(self.cfg.init_alpha), device=self.device, requires_grad=True
        )
        self.build(low, high)  # its initial weights are the agent's first draws
        self._noise = torch.empty(2 * batch_size, act_dim, device=self.device)
        # where the policy's and the update's noise come from (streams.py); None: the global
        self.policy_generator: torch.Generator | None = None
        self.update_generator: torch.Generator | None = None

    def build(self, low: np.ndarray, high: np.ndarray) -> None:
        """The networks and their optimisers, CleanRL's."""
        obs_dim, act_dim, cfg = self.obs_dim, self.act_dim, self.cfg
        self.actor = Actor(obs_dim, act_dim, cfg.hidden, low, high).to(self.device)
        self.qf1 = SoftQNetwork(obs_dim, act_dim, cfg.hidden).to(self.device)
        self.qf2 = SoftQNetwork(obs_dim, act_dim, cfg.hidden).to(self.device)
        self.qf1_target = SoftQNetwork(obs_dim, act_dim, cfg.hidden).to(self.device)
        self.qf2_target = SoftQNetwork(obs_dim, act_dim, cfg.hidden).to(self.device)
        self.qf1_target.load_state_dict(self.qf1.state_dict())
        self.qf2_target.load_state_dict(self.qf2.state_dict())
        self.q_optimizer = torch.optim.Adam(
            [*self.qf1.parameters(), *self.qf2.parameters()], lr=cfg.lr
        )
        self.actor_optimizer = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr)
        self.a_optimizer = torch.optim.Adam([self.log_alpha], lr=cfg.lr)

    @torch.no_grad()
    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        """An action for one observation (stochastic unless ``deterministic``)."""
        o = torch.as_tensor(obs, dtype=torch.float32, device=self.device).unsqueeze(0)
        if deterministic:  # no draw: the policy's stream moves only when it samples
            a = self.mode(o)
        else:
            noise = torch.randn(
                1, self.act_dim, device=self.device, generator=self.policy_generator
            )
            a = self.sample(o, noise)
        return a.squeeze(0).cpu().numpy()

    def mode(self, obs: torch.Tensor) -> torch.Tensor:
        """The deterministic actions of a batch of observations."""
        mean, _ = self.actor(obs)
        return torch.tanh(mean) * self.actor.action_scale + self.actor.action_bias

    def sample(self, obs: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """The policy's actions for a batch of observations, with the standard normal ``noise``."""
        return self.actor.get_action(obs, noise)[0]

    @torch.no_grad()
    def update_noise(self, n: int) -> torch.Tensor:
        """The standard normal noise of one update on ``n`` states (next actions, then the
        actor's), from the update's generator."""
        return self._noise[: 2 * n].normal_(generator=self.update_generator)

    def update(
        self,
        batch: Batch,
        reward: torch.Tensor | None = None,
        diagnostics: bool = True,
        noise: torch.Tensor | None = None,
    ) -> dict[str, torch.Tensor] | None:
        """One gradient step of the critics, the actor and alpha on ``batch`` with rewards
        ``reward`` (B,) (the environment's, ``batch.reward``, if not given); ``noise``:
        :meth:`update_noise`'s (drawn here if not given). With ``diagnostics``, what CleanRL
        logs, by the names of ``STATS``, as 0-d tensors on the device."""
        n, gamma = batch.obs.shape[0], self.cfg.gamma
        noise = self.update_noise(n) if noise is None else noise
        reward = batch.reward if reward is None else reward
        with torch.no_grad():
            alpha = self.log_alpha.exp()
            next_actions, next_log_pi, _ = self.actor.get_action(batch.next_obs, noise[:n])
            qf1_next = self.qf1_target(batch.next_obs, next_actions)
            qf2_next = self.qf2_target(batch.next_obs, next_actions)
            min_qf_next = torch.min(qf1_next, qf2_next) - alpha * next_log_pi
            next_q_value = reward + (1 - batch.terminated) * gamma * min_qf_next

        with torch.enable_grad():
            qf1_a_values = self.qf1(batch.obs, batch.action)
            qf2_a_values = self.qf2(batch.obs, batch.action)
            qf1_loss = F.mse_loss(qf1_a_values, next_q_value)
            qf2_loss = F.mse_loss(qf2_a_values, next_q_value)
            qf_loss = qf1_loss + qf2_loss
            self.q_optimizer.zero_grad()
            qf_loss.backward()
            self.q_optimizer.step()

            pi, log_pi, _ = self.actor.get_action(batch.obs, noise[n:])
            min_qf_pi = torch.min(self.qf1(batch.obs, pi), self.qf2(batch.obs, pi))
            actor_loss = (alpha * log_pi - min_qf_pi).mean()
            self.actor_optimizer.zero_grad()
            actor_loss.backward()
            self.actor_optimizer.step()

            alpha_loss = -(self.log_alpha * (log_pi.detach() + self.target_entropy)).mean()
            self.a_optimizer.zero_grad()
            alpha_loss.backward()
            self.a_optimizer.step()

        with torch.no_grad():
            tau = self.cfg.tau
            for net, target in ((self.qf1, self.qf1_target), (self.qf2, self.qf2_target)):
                for param, target_param in zip(net.parameters(), target.parameters(), strict=True):
                    target_param.lerp_(param, tau)
            if not diagnostics:
                return None
            q_sum = qf1_a_values.detach().sum() + qf2_a_values.detach().sum()
            return dict(zip(self.STATS, (
                qf_loss.detach(),
                actor_loss.detach(),
                alpha,
                alpha_loss.detach(),  # alpha before its step
                -log_pi.detach().mean(),
                q_sum / (2 * n),
                reward.sum() / n,
            ), strict=True))  # fmt: skip

    def tags(self, means: dict[str, float], batch: int) -> dict[str, float]:
        """The values of ``scalars.SAC_TAGS`` from the means over updates of ``STATS``."""
        return means

    # --- checkpoints --------------------------------------------------------------------------

    def state_dict(self) -> dict:
        """The one layout of every backend: its ``NETS``' and ``OPTIMIZERS``' state dicts by
        name, ``log_alpha`` and the layout's ``format``."""
        state = {name: getattr(self, name).state_dict() for name in (*self.NETS, *self.OPTIMIZERS)}
        state["log_alpha"] = self.log_alpha.detach().clone()
        state["format"] = CHECKPOINT_FORMAT
        return state

    def load_state_dict(self, state: dict) -> None:
        if int(state.get("format", 0)) > CHECKPOINT_FORMAT:
            raise SafexError(
                f"the agent's checkpoint has layout {state['format']}, of a newer safex (this "
                f"one reads up to {CHECKPOINT_FORMAT}): resume it with that safex."
            )
        for name in (*self.NETS, *self.OPTIMIZERS):
            getattr(self, name).load_state_dict(state[name])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
