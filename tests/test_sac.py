"""SAC: the hand-written gradients against autograd, a whole update against a textbook one."""

from __future__ import annotations

import math

import numpy as np
import torch

from safex_cli.agents.sac import SAC, SACConfig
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


def test_update_matches_its_reference_twin():
    """The hand-written update and the reference twin (autograd, torch.optim.Adam: CleanRL's
    textbook update) take one whole step from the same weights with the same noise: the same
    weights after it, and the same training scalars."""
    from safex_cli.agents.reference import ReferenceSAC
    from safex_cli.scalars import SAC_TAGS, sac_means

    torch.manual_seed(1)
    obs_dim, act_dim, n = 5, 2, 32
    low, high = np.array([-1.0, -2.0]), np.array([1.0, 0.5])
    agent = SAC(obs_dim, act_dim, low, high, SACConfig(hidden=32), batch_size=n)
    ref = ReferenceSAC(obs_dim, act_dim, low, high, SACConfig(hidden=32), batch_size=n)
    for mod in ("actor", "critic", "critic_target"):
        getattr(ref, mod).load_state_dict(getattr(agent, mod).state_dict())
    batch = _batch(n, obs_dim, act_dim)
    noise = torch.empty(2 * n, act_dim).normal_(generator=torch.Generator().manual_seed(7))
    fast_stats = agent.update(batch, noise=noise.clone())
    ref_stats = ref.update(batch, noise=noise.clone())
    for mod in ("actor", "critic", "critic_target"):
        for a, b in zip(
            getattr(agent, mod).parameters(), getattr(ref, mod).parameters(), strict=True
        ):
            torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)
    torch.testing.assert_close(agent.log_alpha, ref.log_alpha)
    assert not torch.equal(agent.log_alpha, torch.tensor(math.log(1.0)))  # it did learn
    means = [
        sac_means({k: float(v) for k, v in s.items()}, n, agent.target_entropy)
        for s in (fast_stats, ref_stats)
    ]
    assert list(means[0]) == list(SAC_TAGS) and list(means[1]) == list(SAC_TAGS)
    np.testing.assert_allclose(list(means[0].values()), list(means[1].values()), rtol=1e-4,
                               atol=1e-6)  # fmt: skip
    # and the next step, from the optimisers' states after the first
    batch2 = _batch(n, obs_dim, act_dim, seed=1)
    agent.update(batch2, noise=noise.clone(), diagnostics=False)
    ref.update(batch2, noise=noise.clone(), diagnostics=False)
    for a, b in zip(agent.actor.parameters(), ref.actor.parameters(), strict=True):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)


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
