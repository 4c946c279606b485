"""SAC: the hand-written gradients against autograd, a whole update against a textbook one."""

from __future__ import annotations

import copy
import math

import numpy as np
import torch

from safex_cli.agents.sac import LOG_STD_MAX, LOG_STD_MIN, SAC, SACConfig
from safex_cli.buffer import Batch
from safex_cli.nets import BatchedMLP, FusedAdam


def test_batched_mlp_backward_matches_autograd():
    torch.manual_seed(0)
    net = BatchedMLP(3, [7, 16, 16, 2]).double()
    for p in net.parameters():
        p.grad = torch.zeros_like(p)
    x = torch.randn(5, 7, dtype=torch.float64, requires_grad=True)
    g = torch.randn(3, 5, 2, dtype=torch.float64)
    with torch.no_grad():
        _, inputs = net(x)
        dx = net.backward(g, inputs, input_grad=True).sum(0)
    manual = [p.grad.clone() for p in net.parameters()]
    params = list(net.parameters())
    ref = torch.autograd.grad((net(x)[0] * g).sum(), [*params, x])
    for a, b in zip(manual, ref[:-1], strict=True):
        torch.testing.assert_close(a, b)
    torch.testing.assert_close(dx, ref[-1])


def _batch(n: int, obs_dim: int, act_dim: int, seed: int = 0) -> Batch:
    g = torch.Generator().manual_seed(seed)
    return Batch(
        obs=torch.randn(n, obs_dim, generator=g),
        action=torch.rand(n, act_dim, generator=g) * 2 - 1,
        reward=torch.randn(n, generator=g),
        next_obs=torch.randn(n, obs_dim, generator=g),
        terminated=(torch.rand(n, generator=g) < 0.2).float(),
        safety=torch.zeros(n),
        labelled=torch.zeros(n),
    )


def _reference_update(agent: SAC, batch: Batch, noise: torch.Tensor) -> None:
    """The textbook SAC update with autograd and torch.optim.Adam (CleanRL's order)."""
    actor, critic, target = agent.actor, agent.critic, agent.critic_target
    n, cfg = batch.obs.shape[0], agent.cfg

    def policy(obs, eps):
        out = actor.mlp(obs)[0][0]
        mean, raw = out.split(agent.act_dim, -1)
        log_std = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (torch.tanh(raw) + 1)
        u = mean + log_std.exp() * eps
        s = torch.tanh(u)
        logp = (
            torch.distributions.Normal(mean, log_std.exp()).log_prob(u)
            - torch.log(actor.scale * (1 - s.pow(2)) + 1e-6)
        ).sum(-1)
        return s * actor.scale + actor.center, logp

    critic_opt = torch.optim.Adam(critic.parameters(), lr=cfg.lr)
    actor_opt = torch.optim.Adam(actor.parameters(), lr=cfg.lr)
    alpha_opt = torch.optim.Adam([agent.log_alpha], lr=cfg.lr)
    with torch.no_grad():
        a2, logp2 = policy(batch.next_obs, noise[:n])
        qn = target(torch.cat([batch.next_obs, a2], -1))[0].squeeze(-1).min(0).values
        alpha = agent.log_alpha.exp()
        y = batch.reward + cfg.gamma * (1 - batch.terminated) * (qn - alpha * logp2)
    with torch.enable_grad():
        q = critic(torch.cat([batch.obs, batch.action], -1))[0].squeeze(-1)
        loss = ((q[0] - y) ** 2).mean() + ((q[1] - y) ** 2).mean()
        critic_opt.zero_grad()
        loss.backward()
    critic_opt.step()
    with torch.enable_grad():
        pi, logp = policy(batch.obs, noise[n:])
        q_pi = critic(torch.cat([batch.obs, pi], -1))[0].squeeze(-1).min(0).values
        actor_loss = (alpha * logp - q_pi).mean()
        actor_opt.zero_grad()
        actor_loss.backward()
        alpha_loss = -(agent.log_alpha * (logp.detach() + agent.target_entropy)).mean()
        alpha_opt.zero_grad()
        alpha_loss.backward()
    actor_opt.step()
    alpha_opt.step()
    with torch.no_grad():
        for t, p in zip(target.parameters(), critic.parameters(), strict=True):
            t.lerp_(p, cfg.tau)


def test_update_matches_textbook_sac():
    torch.manual_seed(1)
    obs_dim, act_dim, n = 5, 2, 32
    low, high = np.array([-1.0, -2.0]), np.array([1.0, 0.5])
    agent = SAC(obs_dim, act_dim, low, high, SACConfig(hidden=32), batch_size=n)
    ref = copy.deepcopy(agent)
    batch = _batch(n, obs_dim, act_dim)
    torch.manual_seed(7)
    agent.update(batch)
    torch.manual_seed(7)
    noise = torch.empty(2 * n, act_dim).normal_()
    _reference_update(ref, batch, noise)
    for mod in ("actor", "critic", "critic_target"):
        for a, b in zip(
            getattr(agent, mod).parameters(), getattr(ref, mod).parameters(), strict=True
        ):
            torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)
    torch.testing.assert_close(agent.log_alpha, ref.log_alpha)
    assert not torch.equal(agent.log_alpha, torch.tensor(math.log(1.0)))  # it did learn


def test_fused_adam_matches_torch_adam():
    torch.manual_seed(0)
    p1 = torch.randn(10, requires_grad=True)
    p2 = p1.detach().clone().requires_grad_(True)
    p1.grad = torch.zeros_like(p1)
    mine, theirs = FusedAdam([p1], lr=1e-2), torch.optim.Adam([p2], lr=1e-2)
    for _ in range(5):
        g = torch.randn(10)
        p1.grad.copy_(g)
        p2.grad = g.clone()
        mine.step()
        theirs.step()
    torch.testing.assert_close(p1, p2)


def test_state_dict_round_trip_gives_same_actions(tmp_path):
    agent = SAC(4, 2, -np.ones(2), np.ones(2), SACConfig(hidden=16), batch_size=8)
    for _ in range(3):
        agent.update(_batch(8, 4, 2, seed=_))
    torch.save(agent.state_dict(), tmp_path / "a.pt")
    other = SAC(4, 2, -np.ones(2), np.ones(2), SACConfig(hidden=16), batch_size=8)
    other.load_state_dict(torch.load(tmp_path / "a.pt", weights_only=True))
    obs = np.arange(4, dtype=np.float32)
    np.testing.assert_array_equal(
        agent.act(obs, deterministic=True), other.act(obs, deterministic=True)
    )
    torch.manual_seed(3)
    agent.update(_batch(8, 4, 2, seed=9))
    torch.manual_seed(3)
    other.update(_batch(8, 4, 2, seed=9))
    for a, b in zip(agent.critic.parameters(), other.critic.parameters(), strict=True):
        assert torch.equal(a, b)  # optimiser state came back too


def test_actions_respect_bounds():
    low, high = np.array([-0.4, 0.0]), np.array([0.4, 3.0])
    agent = SAC(3, 2, low, high, SACConfig(hidden=8), batch_size=4)
    acts = np.stack([agent.act(np.random.default_rng(i).normal(size=3)) for i in range(200)])
    assert np.all(acts >= low - 1e-6) and np.all(acts <= high + 1e-6)
