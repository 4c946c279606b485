"""SAC: the hand-written gradients against autograd, the backend's whole update against the plain
module's (CleanRL's textbook update) from the same weights."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from safex_cli.agents.sac import SAC as PlainSAC
from safex_cli.agents.sac_fast import FastSAC as SAC
from safex_cli.buffer import Batch
from safex_cli.config import SACConfig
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


def load_fast_weights(plain: PlainSAC, fast: SAC) -> None:
    """The backend's weights into the plain module: its batched twin critics (weights
    (2, in, out)) into qf1 and qf2 (and their targets), its actor's last layer (mean, then log
    std) into fc_mean and fc_logstd."""
    with torch.no_grad():
        for k, (q, target) in enumerate(((plain.qf1, plain.qf1_target),
                                         (plain.qf2, plain.qf2_target))):  # fmt: skip
            for layers, batched in ((q, fast.critic), (target, fast.critic_target)):
                for layer, w, b in zip((layers.fc1, layers.fc2, layers.fc3), batched.weights,
                                       batched.biases, strict=True):  # fmt: skip
                    layer.weight.copy_(w[k].T)
                    layer.bias.copy_(b[k, 0])
        mlp, a = fast.actor.mlp, plain.act_dim
        hidden = (plain.actor.fc1, plain.actor.fc2)
        for layer, w, b in zip(hidden, mlp.weights[:2], mlp.biases[:2], strict=True):
            layer.weight.copy_(w[0].T)
            layer.bias.copy_(b[0, 0])
        w, b = mlp.weights[2][0], mlp.biases[2][0, 0]
        plain.actor.fc_mean.weight.copy_(w[:, :a].T)
        plain.actor.fc_mean.bias.copy_(b[:a])
        plain.actor.fc_logstd.weight.copy_(w[:, a:].T)
        plain.actor.fc_logstd.bias.copy_(b[a:])
        plain.log_alpha.copy_(fast.log_alpha)


def test_the_backend_update_matches_the_plain_module():
    """The hand-written update (the backend) and the plain module (autograd, torch.optim.Adam:
    CleanRL's textbook update, its names) take two whole steps from the same weights with the
    same noise: the same weights after each, the same actions, and the same training scalars
    (the plain module's, CleanRL's quantities by tag; the backend's, from its sums)."""
    from safex_cli.scalars import SAC_TAGS

    torch.manual_seed(1)
    obs_dim, act_dim, n = 5, 2, 32
    low, high = np.array([-1.0, -2.0]), np.array([1.0, 0.5])
    agent = SAC(obs_dim, act_dim, low, high, SACConfig(hidden=32), batch_size=n)
    plain = PlainSAC(obs_dim, act_dim, low, high, SACConfig(hidden=32), batch_size=n)
    load_fast_weights(plain, agent)
    obs = np.linspace(-1, 1, obs_dim, dtype=np.float32)
    np.testing.assert_allclose(agent.act(obs, True), plain.act(obs, True), rtol=1e-5, atol=1e-6)
    batch = _batch(n, obs_dim, act_dim)
    noise = torch.empty(2 * n, act_dim).normal_(generator=torch.Generator().manual_seed(7))
    fast_stats = agent.update(batch, noise=noise.clone())
    plain_stats = plain.update(batch, noise=noise.clone())
    means = [
        sac.tags({k: float(v) for k, v in s.items()}, n)
        for sac, s in ((agent, fast_stats), (plain, plain_stats))
    ]
    assert list(means[0]) == list(SAC_TAGS) and list(means[1]) == list(SAC_TAGS)
    assert list(plain_stats) == list(SAC_TAGS)  # the plain module returns the tags themselves
    np.testing.assert_allclose(list(means[0].values()), list(means[1].values()), rtol=1e-4,
                               atol=1e-6)  # fmt: skip
    assert not torch.equal(agent.log_alpha, torch.tensor(math.log(1.0)))  # it did learn
    agent.update(_batch(n, obs_dim, act_dim, seed=1), noise=noise.clone(), diagnostics=False)
    plain.update(_batch(n, obs_dim, act_dim, seed=1), noise=noise.clone(), diagnostics=False)
    again = PlainSAC(obs_dim, act_dim, low, high, SACConfig(hidden=32), batch_size=n)
    load_fast_weights(again, agent)  # the backend's weights after two steps, in plain layout
    for name in ("actor", "qf1", "qf2", "qf1_target", "qf2_target"):
        mine, theirs = getattr(plain, name).state_dict(), getattr(again, name).state_dict()
        for key in mine:
            torch.testing.assert_close(mine[key], theirs[key], rtol=1e-4, atol=1e-6)
    torch.testing.assert_close(plain.log_alpha, agent.log_alpha)


@pytest.mark.parametrize("sac", [SAC, PlainSAC], ids=["backend", "plain"])
def test_state_dict_round_trip_gives_same_actions_and_steps(tmp_path, sac):
    agent = sac(4, 2, -np.ones(2), np.ones(2), SACConfig(hidden=16), batch_size=8)
    for k in range(3):
        agent.update(_batch(8, 4, 2, seed=k))
    torch.save(agent.state_dict(), tmp_path / "a.pt")
    other = sac(4, 2, -np.ones(2), np.ones(2), SACConfig(hidden=16), batch_size=8)
    other.load_state_dict(torch.load(tmp_path / "a.pt", weights_only=True))
    obs = np.arange(4, dtype=np.float32)
    np.testing.assert_array_equal(
        agent.act(obs, deterministic=True), other.act(obs, deterministic=True)
    )
    noise = torch.randn(16, 2)
    agent.update(_batch(8, 4, 2, seed=9), noise=noise.clone())
    other.update(_batch(8, 4, 2, seed=9), noise=noise.clone())
    mine, theirs = agent.state_dict(), other.state_dict()  # optimiser state came back too
    for name in ("actor",):
        for key, value in mine[name].items():
            assert torch.equal(value, theirs[name][key]), key


def test_the_backend_is_picked_beneath_its_plain_module_and_shares_its_checkpoint_layout(tmp_path):
    """``backends.pick`` gives the plain module with ``impl=reference`` and the backend, its
    subclass, otherwise; both save one layout with its format, and a newer format is refused in
    one sentence, where a checkpoint of the layout before it was numbered still loads."""
    from safex_cli.backends import pick
    from safex_cli.errors import SafexError

    assert pick(PlainSAC, "reference") is PlainSAC
    assert pick(PlainSAC, "auto") is SAC and issubclass(SAC, PlainSAC)
    for sac in (SAC, PlainSAC):
        agent = sac(4, 2, -np.ones(2), np.ones(2), SACConfig(hidden=16), batch_size=8)
        state = agent.state_dict()
        assert state["format"] == 1 and set(state) == {*sac.NETS, *sac.OPTIMIZERS, "log_alpha",
                                                       "format"}  # fmt: skip
        older = {k: v for k, v in state.items() if k != "format"}
        sac(4, 2, -np.ones(2), np.ones(2), SACConfig(hidden=16)).load_state_dict(older)
        with pytest.raises(SafexError, match="layout 2, of a newer safex"):
            agent.load_state_dict({**state, "format": 2})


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


@pytest.mark.parametrize("sac", [SAC, PlainSAC], ids=["backend", "plain"])
def test_actions_respect_bounds(sac):
    low, high = np.array([-0.4, 0.0]), np.array([0.4, 3.0])
    agent = sac(3, 2, low, high, SACConfig(hidden=8), batch_size=4)
    acts = np.stack([agent.act(np.random.default_rng(i).normal(size=3)) for i in range(200)])
    assert np.all(acts >= low - 1e-6) and np.all(acts <= high + 1e-6)


def test_every_learner_is_a_learner_and_its_backend_is_beneath_it():
    """SAC, every registered reward module and the safety learner, plain and backend, satisfy
    the one learner protocol; each backend subclasses the plain module that names it."""
    import importlib

    from safex_cli.algorithms import REGISTRY
    from safex_cli.backends import Learner, pick
    from safex_cli.config import make_config
    from safex_cli.safety.learner import SafetyLearner, SafetyModel

    made = []
    for impl in ("reference", "auto"):
        made.append(pick(PlainSAC, impl)(4, 2, -np.ones(2), np.ones(2), SACConfig(hidden=16)))
        for entry in REGISTRY.values():
            if entry.module is not None:
                where, _, name = entry.module.partition(":")
                cfg = make_config("hopper", entry.name, profile="smoke", settings={"impl": impl})
                made.append(getattr(importlib.import_module(where), name)(cfg, 11, 3))
        model = pick(SafetyModel, impl)(11)
        made.append(pick(SafetyLearner, impl)(model))
    assert all(isinstance(learner, Learner) for learner in made)
    for plain in {type(m) for m in made[: len(made) // 2]}:
        backend = pick(plain, "auto")
        assert backend is plain or (issubclass(backend, plain) and backend.BACKEND is None)
    assert len({type(m) for m in made}) > len(made) // 2  # some have a backend
