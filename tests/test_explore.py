"""Proto and L2E: their pieces, their exploration signal, and runs that use them."""

from __future__ import annotations

import copy

import pytest
import torch
import torch.nn.functional as F

from safex_cli.agents.base import learning_reward
from safex_cli.agents.l2e import Disagreement
from safex_cli.agents.l2e_fast import FastDisagreement, ForwardModels
from safex_cli.agents.proto import Proto, sinkhorn_knopp
from safex_cli.agents.proto_fast import FastProto, kth_largest
from safex_cli.algorithms import REGISTRY
from safex_cli.buffer import Batch, ReplayBuffer, random_buffer
from safex_cli.config import PAPER_ALGOS
from safex_cli.envs import make_env
from tests.test_train import kill_and_resume, rows

METHODS = [a.name for a in REGISTRY.values() if a.module is not None]  # every exploration module
OUTSIDE = [name for name in REGISTRY if name not in PAPER_ALGOS]  # left out of the paper's grids


def _batch(obs: torch.Tensor, act_dim: int = 2) -> Batch:
    n = len(obs)
    return Batch(
        obs=obs,
        action=torch.zeros(n, act_dim),
        reward=torch.zeros(n),
        next_obs=obs,
        terminated=torch.zeros(n),
        safety=torch.zeros(n),
        labelled=torch.zeros(n),
    )


def test_sinkhorn_codes_row_and_column_sums():
    torch.manual_seed(0)
    b, k = 256, 64
    scores = (torch.rand(b, k) * 2 - 1) / 0.1  # cosine similarities over the temperature
    codes = sinkhorn_knopp(scores)  # URLB's 3 iterations
    torch.testing.assert_close(codes.sum(1), torch.ones(b))  # each state: a distribution
    cols = codes.sum(0)  # each prototype gets about b / k states ...
    raw = torch.softmax(scores, dim=1).sum(0)
    assert cols.std() < raw.std() / 2  # ... much more evenly than under a plain softmax
    converged = sinkhorn_knopp(scores, iterations=200).sum(0)
    torch.testing.assert_close(converged, torch.full((k,), b / k), rtol=0.05, atol=0.0)


def test_proto_rewards_novel_states_more():
    torch.manual_seed(0)
    proto = Proto(obs_dim=6, num_protos=32, queue_size=128)
    # the embedding is normalised, so novelty is a new direction: a cluster along another axis
    axis = torch.eye(6)
    seen = torch.randn(256, 6) * 0.1 + axis[0]
    for _ in range(20):
        proto.update(_batch(seen))
    familiar = proto.reward(_batch(seen[:64]))
    novel = proto.reward(_batch(torch.randn(64, 6) * 0.1 + axis[1]))
    assert novel.mean() > 2 * familiar.mean(), (novel.mean(), familiar.mean())


def test_proto_learning_step_gradients_match_autograd():
    torch.manual_seed(0)
    proto = FastProto(obs_dim=6, num_protos=32, queue_size=128).double()
    obs, next_obs = torch.randn(40, 6, dtype=torch.float64), torch.randn(40, 6, dtype=torch.float64)
    reference = copy.deepcopy(proto)
    with torch.no_grad():
        proto.update_proto(obs, next_obs)  # leaves its gradients in .grad
    # the loss as URLB's update_proto writes it, differentiated by autograd
    with torch.no_grad():
        reference.protos.weight.copy_(F.normalize(reference.protos.weight, dim=1))
        t = F.normalize(reference.predictor_target(next_obs), dim=1)
        codes = sinkhorn_knopp(reference.protos(t) / reference.temperature)
    s = F.normalize(reference.projector(reference.predictor(obs)), dim=1)
    log_p = F.log_softmax(reference.protos(s) / reference.temperature, dim=1)
    (-(codes * log_p).sum(1).mean()).backward()
    for (name, mine), ref in zip(proto.named_parameters(), reference.parameters(), strict=True):
        if ref.grad is not None:
            torch.testing.assert_close(mine.grad, ref.grad, msg=name)


def _urlb_proto_step(ref: Proto, obs, next_obs, candidates) -> torch.Tensor:
    """URLB's update_proto, compute_intr_reward and soft update, with autograd and torch.optim
    (the candidates given, since the two draw them from different random streams)."""
    opt = torch.optim.Adam(
        [*ref.predictor.parameters(), *ref.projector.parameters(), *ref.protos.parameters()],
        lr=ref.lr,
    )
    with torch.no_grad():
        ref.protos.weight.copy_(F.normalize(ref.protos.weight, dim=1))
    s = F.normalize(ref.projector(ref.predictor(obs)), dim=1)
    log_p_s = F.log_softmax(ref.protos(s) / ref.temperature, dim=1)
    with torch.no_grad():
        t = F.normalize(ref.predictor_target(next_obs), dim=1)  # no target projector
        q_t = sinkhorn_knopp(ref.protos(t) / ref.temperature)
    opt.zero_grad()
    (-(q_t * log_p_s).sum(dim=1).mean()).backward()
    opt.step()
    with torch.no_grad():
        ref.protos.weight.copy_(F.normalize(ref.protos.weight, dim=1))
        z = F.normalize(ref.predictor(next_obs), dim=1)  # the online predictor, after the step
        k = len(candidates)
        ref.queue[ref.queue_ptr : ref.queue_ptr + k] = z[candidates]
        z_to_q = torch.norm(z[:, None, :] - ref.queue[None, :, :], dim=2, p=2)
        own = candidates[None, :] == torch.arange(len(z))[:, None]  # safex's one departure
        z_to_q[:, ref.queue_ptr : ref.queue_ptr + k][own] = float("inf")
        reward = torch.topk(z_to_q, ref.topk, dim=1, largest=False).values[:, -1]
        targets, online = ref.predictor_target.parameters(), ref.predictor.parameters()
        for p_t, p in zip(targets, online, strict=True):
            p_t.lerp_(p, ref.target_tau)
    return reward


@pytest.mark.parametrize("kind", [Proto, FastProto], ids=["plain", "backend"])
def test_proto_step_is_urlbs_update_proto_and_compute_intr_reward(kind):
    """The plain module's step and its hand-written backend's against URLB's, from the same
    weights and queue."""
    torch.manual_seed(0)
    proto = kind(obs_dim=6, num_protos=32, queue_size=128).double()
    with torch.no_grad():  # a queue with entries from earlier batches (and a fresh Adam)
        proto.queue.copy_(
            F.normalize(torch.randn(128, 6, dtype=torch.float64) @ proto.predictor.weight.T)
        )
    proto.queue_ptr = 64
    assert not hasattr(proto, "projector_target")
    ref = copy.deepcopy(proto)
    batch = _batch(torch.randn(64, 6, dtype=torch.float64))
    batch.next_obs = torch.randn(64, 6, dtype=torch.float64)
    ptr = proto.queue_ptr
    reward, metrics = learning_reward(proto, batch)
    assert set(metrics) == {"repr_loss"} and metrics["repr_loss"] > 0
    # which state each prototype queued: the batch row its new queue entry equals
    z = F.normalize(proto.predictor(batch.next_obs), dim=1)
    candidates = torch.cdist(proto.queue[ptr : ptr + 32], z).argmin(1)
    torch.testing.assert_close(proto.queue[ptr : ptr + 32], z[candidates])
    expected = _urlb_proto_step(ref, batch.obs, batch.next_obs, candidates)
    torch.testing.assert_close(reward, expected)
    nets = torch.nn.Module.state_dict  # the weights, without the optimiser
    for (name, mine), theirs in zip(nets(proto).items(), nets(ref).values(), strict=True):
        torch.testing.assert_close(mine, theirs, msg=name)


def test_proto_networks_start_orthogonal_as_urlbs_weight_init():
    proto = Proto(obs_dim=11)
    w = proto.projector[0].weight  # 512 x 128: orthonormal columns
    torch.testing.assert_close(w.T @ w, torch.eye(128), atol=1e-5, rtol=0)
    assert proto.predictor.bias.abs().max() == 0
    torch.testing.assert_close(proto.predictor_target.weight, proto.predictor.weight)


@pytest.fixture(scope="module")
def hopper_buffer() -> ReplayBuffer:
    """5000 real Hopper-v5 transitions of the random policy, episodes closed."""
    return random_buffer(make_env("hopper"), 5000)


@pytest.mark.parametrize("exclude", [True, False])
def test_proto_rewards_are_not_zeroed_by_a_batchs_own_copies(hopper_buffer, exclude):
    torch.manual_seed(0)
    proto = FastProto(obs_dim=11, exclude_own_copies=exclude)  # 512 prototypes, a queue of 2048
    for _ in range(4):  # fills the queue
        proto.update(hopper_buffer.sample(256))
    zeros = torch.cat([(proto.update(hopper_buffer.sample(256))["reward"] == 0) for _ in range(8)])
    if exclude:
        assert zeros.float().mean() < 0.02
    else:  # the copies a batch queues of itself: a state picked 3 times is its own 3rd neighbour
        assert zeros.float().mean() > 0.05


def test_kth_largest_matches_topk_with_repeats():
    torch.manual_seed(0)
    x = torch.randn(64, 2048)
    x[0, :5] = 9.0  # the k largest all in one chunk
    x[1, ::64] = 7.0  # a tie across every chunk
    x[2] = 0.0  # all equal
    x[3, [5, 700, 1900]] = 4.0  # in three different chunks
    for k in (1, 2, 3, 5):
        torch.testing.assert_close(kth_largest(x, k), x.topk(k, dim=1).values[:, -1])


def test_proto_reward_is_the_distance_to_the_kth_nearest_queue_entry():
    torch.manual_seed(0)
    proto = FastProto(obs_dim=6)  # the paper profile's sizes: 512 prototypes, a queue of 2048
    obs = torch.randn(64, 6)
    for steps in (1, 8):  # a queue with entries still zero, then a full one
        for _ in range(steps):
            proto.update(_batch(torch.randn(256, 6)))
        z = F.normalize(proto.predictor(obs), dim=1).detach()
        expected = torch.cdist(z, proto.queue).sort(dim=1).values[:, proto.topk - 1]
        torch.testing.assert_close(proto.reward(_batch(obs)), expected, atol=1e-5, rtol=1e-4)


def test_forward_models_backward_matches_autograd():
    torch.manual_seed(0)
    models = ForwardModels(n=5, in_dim=6, hidden=32, out_dim=4).double()
    for p in models.parameters():
        p.grad = torch.zeros_like(p)
    x = torch.randn(17, 6, dtype=torch.float64)
    grad_out = torch.randn(5, 17, 4, dtype=torch.float64)
    with torch.no_grad():
        out, cache = models(x)
        models.backward(grad_out, cache)
    # the same five models, one at a time, with autograd
    w1 = models.w1.detach().clone().requires_grad_()
    w2 = models.w2.detach().clone().requires_grad_()
    b2 = models.b2.detach().clone().requires_grad_()
    loss = 0.0
    for k in range(5):
        cols = slice(32 * k, 32 * (k + 1))
        h = torch.relu(x @ w1[:-1, cols] + w1[-1, cols])
        out_k = h @ w2[k].T + b2[k]
        torch.testing.assert_close(out[k], out_k.detach())
        loss = loss + (grad_out[k] * out_k).sum()
    loss.backward()
    for mine, ref in ((models.w1, w1), (models.w2, w2), (models.b2, b2)):
        torch.testing.assert_close(mine.grad, ref.grad)


@pytest.mark.parametrize("kind", [Disagreement, FastDisagreement], ids=["plain", "backend"])
def test_disagreement_step_is_urlbs_update_disagreement_and_reward(kind):
    """The plain module's step and its hand-written backend's against URLB's, from the same
    weights."""
    torch.manual_seed(0)
    plain = Disagreement(obs_dim=4, act_dim=2, hidden=32, lr=1e-3).double()
    theirs = copy.deepcopy(plain.ensemble)
    model = plain
    if kind is FastDisagreement:
        model = FastDisagreement(obs_dim=4, act_dim=2, hidden=32, lr=1e-3).double()
        model.copy_from(plain)
    batch = _batch(torch.randn(50, 4, dtype=torch.float64))
    batch.action = torch.randn(50, 2, dtype=torch.float64)
    batch.next_obs = torch.randn(50, 4, dtype=torch.float64)
    reward, metrics = learning_reward(model, batch)

    # URLB: five nn.Sequential models, loss = mean L2 norm of the errors, torch.optim.Adam,
    # then torch.var (unbiased) of the predictions of the updated models, mean over dimensions
    x = torch.cat([batch.obs, batch.action], -1)
    opt = torch.optim.Adam(theirs.parameters(), lr=1e-3)
    errors = torch.cat(
        [torch.norm(batch.next_obs - m(x), dim=-1, p=2, keepdim=True) for m in theirs], dim=1
    )
    opt.zero_grad()
    errors.mean().backward()
    opt.step()
    with torch.no_grad():
        expected = torch.var(torch.stack([m(x) for m in theirs]), dim=0).mean(dim=-1)
    torch.testing.assert_close(reward, expected)
    torch.testing.assert_close(metrics["disagreement_loss"], errors.mean().detach())
    if kind is FastDisagreement:  # the updated weights, in the backend's layout
        plain.ensemble.load_state_dict(theirs.state_dict())
        updated = FastDisagreement(obs_dim=4, act_dim=2, hidden=32).double()
        updated.copy_from(plain)
        theirs = updated.models
        mine = model.models
    else:
        mine = model.ensemble
    for a, b in zip(mine.parameters(), theirs.parameters(), strict=True):
        torch.testing.assert_close(a, b)


def test_disagreement_is_larger_outside_the_trained_region():
    torch.manual_seed(0)
    model = FastDisagreement(obs_dim=4, act_dim=2, hidden=64, lr=1e-3)
    inside = torch.rand(256, 4)
    for _ in range(300):
        model.update(_batch(inside))
    seen = model.reward(_batch(torch.rand(128, 4)))
    unseen = model.reward(_batch(torch.rand(128, 4) + 4.0))
    assert unseen.mean() > 5 * seen.mean(), (unseen.mean(), seen.mean())


def test_disagreement_models_learn_the_dynamics():
    torch.manual_seed(1)
    model = FastDisagreement(obs_dim=3, act_dim=2, hidden=64, lr=1e-3)
    obs = torch.randn(256, 3)
    batch = _batch(obs)
    batch.next_obs = obs * 0.5 + 1.0
    before = (model.models(torch.cat([obs, batch.action], -1))[0] - batch.next_obs).square().mean()
    for _ in range(200):
        model.update(batch)
    after = (model.models(torch.cat([obs, batch.action], -1))[0] - batch.next_obs).square().mean()
    assert after < before / 10


@pytest.mark.parametrize("algo", METHODS)
def test_smoke_run_has_intrinsic_returns_and_resumes(safex, tmp_path, algo):
    args = [
        "--algo",
        algo,
        "--task",
        "hopper",
        "--profile",
        "smoke",
        "--episodes-per-phase",
        "8",
        "--checkpoint-every",
        "3",
    ]
    assert safex("train", *args, "--out", "ref").code == 0
    log = rows(tmp_path / "ref")
    assert all(float(r["intrinsic_return"]) > 0 for r in log)
    assert kill_and_resume(safex, args, tmp_path / "killed") == log


class _UrlbRMS:
    """URLB's ``utils.RMS``, as it is written there."""

    def __init__(self, epsilon=1e-4, shape=(1,)):
        self.M, self.S, self.n = torch.zeros(shape), torch.ones(shape), epsilon

    def __call__(self, x):
        bs = x.size(0)
        delta = torch.mean(x, dim=0) - self.M
        new_M = self.M + delta * bs / (self.n + bs)
        new_S = (
            self.S * self.n
            + torch.var(x, dim=0) * bs
            + torch.square(delta) * self.n * bs / (self.n + bs)
        ) / (self.n + bs)
        self.M, self.S = new_M, new_S
        self.n += bs
        return self.M, self.S


class _UrlbRND(torch.nn.Module):
    """URLB's ``agent/rnd.py`` RND on states (no encoder, no augmentation)."""

    def __init__(self, obs_dim, hidden_dim, rnd_rep_dim, clip_val=5.0):
        super().__init__()
        self.clip_val = clip_val
        self.normalize_obs = torch.nn.BatchNorm1d(obs_dim, affine=False)

        def mlp():
            return torch.nn.Sequential(
                torch.nn.Linear(obs_dim, hidden_dim), torch.nn.ReLU(),
                torch.nn.Linear(hidden_dim, hidden_dim), torch.nn.ReLU(),
                torch.nn.Linear(hidden_dim, rnd_rep_dim),
            )  # fmt: skip

        self.predictor, self.target = mlp(), mlp()
        for param in self.target.parameters():
            param.requires_grad = False

    def forward(self, obs):
        obs = self.normalize_obs(obs)
        obs = torch.clamp(obs, -self.clip_val, self.clip_val)
        prediction, target = self.predictor(obs), self.target(obs)
        return torch.square(target.detach() - prediction).mean(dim=-1, keepdim=True)


def test_rnd_step_is_urlbs_update_rnd_and_compute_intr_reward():
    """From the same weights, three learning steps on three batches: the same rewards, the
    same predictor and the same running statistics as URLB's RNDAgent's update_rnd followed
    by compute_intr_reward; a score outside a learning step moves nothing."""
    from safex_cli.agents.rnd import RND

    torch.manual_seed(0)
    mine = RND(6, hidden=32, rep_dim=16, lr=1e-3)
    theirs = _UrlbRND(6, 32, 16)
    theirs.predictor.load_state_dict(mine.predictor.state_dict())
    theirs.target.load_state_dict(mine.target.state_dict())
    theirs.train()
    rms, opt = _UrlbRMS(), torch.optim.Adam(theirs.parameters(), lr=1e-3)
    for k in range(3):
        obs = torch.randn(64, 6) * (k + 1) + k
        reward, metrics = learning_reward(mine, _batch(obs))
        loss = theirs(obs).mean()  # update_rnd
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        with torch.no_grad():  # compute_intr_reward
            error = theirs(obs)
            _, var = rms(error)
            expected = 1.0 * error / (torch.sqrt(var) + 1e-8)
        torch.testing.assert_close(reward, expected.squeeze(-1))
        torch.testing.assert_close(metrics["rnd_loss"], loss.detach())
    for a, b in zip(mine.predictor.parameters(), theirs.predictor.parameters(), strict=True):
        torch.testing.assert_close(a, b)
    torch.testing.assert_close(mine.err_var, rms.S)
    before = copy.deepcopy(mine.state_dict())
    mine.reward(_batch(torch.randn(5, 6)))  # an episode's score at its end
    after = mine.state_dict()
    for key, value in before["module"].items():
        torch.testing.assert_close(after["module"][key], value, rtol=0, atol=0)


def test_rnd_networks_start_orthogonal_and_rnd_is_left_out_of_the_papers_grids():
    from safex_cli.agents.rnd import RND
    from safex_cli.grid import GridSpec, reproduce_spec

    net = RND(11, hidden=64, rep_dim=32)
    w = net.predictor[0].weight  # (64, 11): orthonormal columns
    torch.testing.assert_close(w.T @ w, torch.eye(11), atol=1e-5, rtol=0)
    assert all(float(layer.bias.abs().sum()) == 0 for layer in net.target if hasattr(layer, "bias"))
    assert "rnd" in OUTSIDE
    for algo in OUTSIDE:
        assert algo not in GridSpec(["hopper"]).algos and algo not in reproduce_spec("paper").algos


class _UrlbICM(torch.nn.Module):
    """URLB's ``agent/icm.py`` ICM, as it is written there."""

    def __init__(self, obs_dim, action_dim, hidden_dim):
        super().__init__()
        self.forward_net = torch.nn.Sequential(
            torch.nn.Linear(obs_dim + action_dim, hidden_dim), torch.nn.ReLU(),
            torch.nn.Linear(hidden_dim, obs_dim),
        )  # fmt: skip
        self.backward_net = torch.nn.Sequential(
            torch.nn.Linear(2 * obs_dim, hidden_dim), torch.nn.ReLU(),
            torch.nn.Linear(hidden_dim, action_dim), torch.nn.Tanh(),
        )  # fmt: skip

    def forward(self, obs, action, next_obs):
        next_obs_hat = self.forward_net(torch.cat([obs, action], dim=-1))
        action_hat = self.backward_net(torch.cat([obs, next_obs], dim=-1))
        forward_error = torch.norm(next_obs - next_obs_hat, dim=-1, p=2, keepdim=True)
        backward_error = torch.norm(action - action_hat, dim=-1, p=2, keepdim=True)
        return forward_error, backward_error


def test_icm_step_is_urlbs_update_icm_and_compute_intr_reward():
    """From the same weights, three learning steps on three batches: the same losses, rewards
    and weights as URLB's ICMAgent's update_icm followed by compute_intr_reward (the reward of
    the updated forward model); its networks start orthogonal; a score changes nothing."""
    from safex_cli.agents.icm import ICM

    torch.manual_seed(0)
    mine = ICM(6, 3, hidden=32, lr=1e-3, scale=0.5)
    w = mine.forward_net[0].weight  # (32, 9): orthonormal columns, URLB's weight_init
    torch.testing.assert_close(w.T @ w, torch.eye(9), atol=1e-5, rtol=0)
    theirs = _UrlbICM(6, 3, 32)
    theirs.load_state_dict(dict(mine.named_parameters()))
    opt = torch.optim.Adam(theirs.parameters(), lr=1e-3)
    for k in range(3):
        obs, next_obs = torch.randn(64, 6) + k, torch.randn(64, 6) * (k + 1)
        action = torch.rand(64, 3) * 2 - 1
        batch = Batch(obs, action, torch.zeros(64), next_obs, torch.zeros(64),
                      torch.zeros(64), torch.zeros(64))  # fmt: skip
        reward, metrics = learning_reward(mine, batch)
        forward, backward = theirs(obs, action, next_obs)  # update_icm
        loss = forward.mean() + backward.mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        with torch.no_grad():  # compute_intr_reward
            expected = torch.log(theirs(obs, action, next_obs)[0] * 0.5 + 1.0)
        torch.testing.assert_close(reward, expected.squeeze(-1))
        torch.testing.assert_close(metrics["icm_loss"], loss.detach())
    for a, b in zip(mine.parameters(), theirs.parameters(), strict=True):
        torch.testing.assert_close(a, b)
    before = copy.deepcopy(mine.state_dict())
    mine.reward(batch)
    for key, value in mine.state_dict()["module"].items():
        torch.testing.assert_close(value, before["module"][key], rtol=0, atol=0)


@pytest.mark.parametrize("algo", ["proto", "l2e"])
def test_a_run_on_the_reference_twins_of_the_modules(safex, tmp_path, algo):
    args = ["--algo", algo, "--task", "hopper", "--profile", "smoke", "--episodes-per-phase", "4"]
    r = safex("train", *args, "--set", "impl=reference", "--checkpoint-every", "2", "--out", "ref")
    assert r.code == 0, r.err
    log = rows(tmp_path / "ref")
    assert len(log) == 8 and all(float(r["intrinsic_return"]) > 0 for r in log)


@pytest.mark.parametrize(
    ("plain", "backend", "older"),
    [(Proto, FastProto, "nets"), (Disagreement, FastDisagreement, "models")],
    ids=["proto", "l2e"],
)
def test_a_backend_subclasses_its_plain_module_and_keeps_its_checkpoint_layout(
    tmp_path, plain, backend, older
):
    """The registry's factory is in the plain file and picks the backend by ``impl``; the
    backend saves the plain module's layout, and a checkpoint an older safex wrote in the
    backend's own layout (``older``) loads into the same weights and optimiser."""
    import importlib

    from safex_cli.backends import pick
    from safex_cli.config import make_config

    entry = REGISTRY[{Proto: "proto", Disagreement: "l2e"}[plain]]
    assert entry.module.split(":")[0] == plain.__module__
    factory = importlib.import_module(plain.__module__).build
    for impl, kind in (("reference", plain), ("auto", backend)):
        cfg = make_config(algo=entry.name, task="hopper", profile="smoke", impl=impl)
        assert type(factory(cfg, 11, 3)) is kind is pick(plain, impl)
    assert issubclass(backend, plain)
    args = (6,) if plain is Proto else (6, 2)
    kw = {"num_protos": 16, "queue_size": 64} if plain is Proto else {"hidden": 32}
    module = backend(*args, **kw)
    for _ in range(2):
        module.update(_batch(torch.randn(32, 6)))
    state = module.state_dict()
    assert state["format"] == 1 and "module" in state and "opt" in state
    weights = state["module"]
    # FastProto's own layout: the same keys under "nets"; FastDisagreement's: the ForwardModels'
    # own state dict under "models"
    old = weights if plain is Proto else {k.removeprefix("models."): v for k, v in weights.items()}
    saved_then = {**{k: v for k, v in state.items() if k not in ("module", "format")}, older: old}
    torch.save(saved_then, tmp_path / "older.pt")
    again = backend(*args, **kw)
    again.load_state_dict(torch.load(tmp_path / "older.pt", weights_only=True))
    batch = _batch(torch.randn(32, 6))
    torch.testing.assert_close(again.reward(batch), module.reward(batch), rtol=0, atol=0)
    mine, theirs = again.optimiser().state_dict(), module.optimiser().state_dict()
    assert mine.keys() == theirs.keys()
    for key in mine:  # the fused Adam's moments and step counts, one tensor per parameter
        assert all(torch.equal(a, b) for a, b in zip(mine[key], theirs[key], strict=True)), key


class _UrlbRMS:
    """URLB's ``utils.RMS``, as it is written there."""

    def __init__(self, epsilon: float = 1e-4, shape: tuple = (1,)):
        self.M, self.S, self.n = torch.zeros(shape), torch.ones(shape), epsilon

    def __call__(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        bs = x.size(0)
        delta = torch.mean(x, dim=0) - self.M
        new_m = self.M + delta * bs / (self.n + bs)
        new_s = (self.S * self.n + torch.var(x, dim=0) * bs
                 + torch.square(delta) * self.n * bs / (self.n + bs)) / (self.n + bs)  # fmt: skip
        self.M, self.S, self.n = new_m, new_s, self.n + bs
        return self.M, self.S


def _urlb_pbe(rms: _UrlbRMS, rep: torch.Tensor, k: int, clip: float, avg: bool) -> torch.Tensor:
    """URLB's ``utils.PBE.__call__`` with ``knn_rms``, on the next states (``state_flag``)."""
    b1 = b2 = rep.size(0)
    sim_matrix = torch.norm(rep[:, None, :].view(b1, 1, -1) - rep[None, :, :].view(1, b2, -1),
                            dim=-1, p=2)  # fmt: skip
    reward, _ = sim_matrix.topk(k, dim=1, largest=False, sorted=True)
    if not avg:
        reward = reward[:, -1].reshape(-1, 1)
        reward /= rms(reward)[0]
        reward = torch.maximum(reward - clip, torch.zeros_like(reward))
    else:
        reward = reward.reshape(-1, 1)
        reward /= rms(reward)[0]
        reward = torch.maximum(reward - clip, torch.zeros_like(reward))
        reward = reward.reshape((b1, k)).mean(dim=1, keepdim=True)
    return torch.log(reward + 1.0)


@pytest.mark.parametrize("avg", [True, False], ids=["knn_avg", "kth"])
def test_apt_reward_is_urlbs_particle_based_entropy(avg):
    """APT's step against URLB's ``PBE`` and ``RMS`` over three batches (its rewards and its
    running statistics); a score outside a step moves nothing, is finite before the first step
    (where URLB's running mean is 0) and takes a batch shorter than k."""
    from safex_cli.agents.apt import APT

    torch.manual_seed(0)
    apt, rms = APT(obs_dim=5, knn_avg=avg), _UrlbRMS()
    first = apt.reward(_batch(torch.randn(64, 5)))
    assert torch.isfinite(first).all() and (first > 0).all()
    assert float(apt.dist_mean) == 0 and float(apt.dist_count) == 1e-4  # nothing moved
    for _ in range(3):
        states = torch.randn(256, 5) * torch.rand(1) * 3
        reward, metrics = learning_reward(apt, _batch(states))
        assert metrics == {}
        torch.testing.assert_close(reward, _urlb_pbe(rms, states, 12, 1e-4, avg).squeeze(1))
    torch.testing.assert_close(apt.dist_mean, rms.M)
    torch.testing.assert_close(apt.dist_var, rms.S)
    assert float(apt.dist_count) == pytest.approx(rms.n)
    before = copy.deepcopy(apt.state_dict())
    short = apt.reward(_batch(torch.randn(5, 5)))  # fewer states than k = 12
    assert short.shape == (5,) and torch.isfinite(short).all()
    for key, value in apt.state_dict()["module"].items():
        assert torch.equal(value, before["module"][key]), key
