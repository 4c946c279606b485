"""Would packing pay? K runs' SAC updates stacked as one network, with safex's own kernels.

Packing (several runs of one task and algorithm in one worker process) only pays if one update
of K stacked agents costs less than K updates of one. This measures that before any executor is
built: K safex :class:`SAC` agents, each updated alone, against the same K agents stacked (the
actor one ``BatchedMLP(K)``, the twin critics one ``BatchedMLP(2K)``, ``log_alpha`` a K-vector,
one ``FusedAdam`` per optimiser), on real Hopper-v5 transitions at batch 256, one thread (as a
grid worker runs), interleaved over many short rounds, the least disturbed round counting. The
rest of a training step (action, MuJoCo step, buffer write and sample) stays per run and is
timed too, so the gain per whole step is printed beside the gain per update.

It also says whether a packed run could give the same ``episodes.csv`` as the same run alone:
from the same weights, batches and noise, it compares the stacked agents' weights after
``--check`` updates with the agents updated alone, bit for bit.

    python bench/pack.py [--packs 1,2,4,8] [--rounds 20] [--calls 10] [--check 20]
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable

import torch

from safex_cli.agents.sac import LOG_STD_MAX, LOG_STD_MIN
from safex_cli.agents.sac_fast import FastSAC as SAC
from safex_cli.buffer import Batch, random_buffer
from safex_cli.envs import make_env
from safex_cli.machine import cpu_model
from safex_cli.nets import BatchedMLP, FusedAdam


def _stack(modules: list[BatchedMLP]) -> BatchedMLP:
    """One BatchedMLP holding the given ones' models, in order."""
    sizes = [modules[0].weights[0].shape[1], *(w.shape[2] for w in modules[0].weights)]
    out = BatchedMLP(sum(m.n for m in modules), sizes)
    with torch.no_grad():
        for i, (w, b) in enumerate(zip(out.weights, out.biases, strict=True)):
            w.copy_(torch.cat([m.weights[i] for m in modules]))
            b.copy_(torch.cat([m.biases[i] for m in modules]))
    return out


class PackedSAC:
    """K SAC agents as one: :meth:`SAC.update`'s maths per agent, each tensor with a leading
    K (the critics' 2K: agent k's twins are rows 2k and 2k + 1)."""

    def __init__(self, agents: list[SAC]):
        a0 = agents[0]
        self.k, self.obs_dim, self.act_dim = len(agents), a0.obs_dim, a0.act_dim
        self.cfg, self.target_entropy = a0.cfg, a0.target_entropy
        self.scale, self.center = a0.actor.scale, a0.actor.center
        self.actor = _stack([a.actor.mlp for a in agents])
        self.critic = _stack([a.critic for a in agents])
        self.critic_target = _stack([a.critic_target for a in agents]).requires_grad_(False)
        self.log_alpha = torch.stack([a.log_alpha.detach() for a in agents]).requires_grad_()
        self.critic_opt = FusedAdam(list(self.critic.parameters()), lr=self.cfg.lr)
        self.actor_opt = FusedAdam([*self.actor.parameters(), self.log_alpha], lr=self.cfg.lr)
        self._critic_params = list(self.critic.parameters())
        self._target_params = list(self.critic_target.parameters())

    def _pairs(self, x: torch.Tensor) -> torch.Tensor:
        """(K, B, d) -> (2K, B, d): each agent's input to both of its critics."""
        k, b, d = x.shape
        return x.unsqueeze(1).expand(k, 2, b, d).reshape(2 * k, b, d)

    def _act(self, obs: torch.Tensor, noise: torch.Tensor):
        """Actor.forward with the agents' axis kept."""
        out, inputs = self.actor(obs)
        mean, raw = out.split(self.act_dim, dim=-1)
        t = torch.tanh(raw)
        log_std = (t + 1).mul_(0.5 * (LOG_STD_MAX - LOG_STD_MIN)).add_(LOG_STD_MIN)
        std = log_std.exp()
        s = torch.addcmul(mean, std, noise).tanh_()
        one_minus_s2 = 1 - s * s
        jac = self.scale * one_minus_s2 + 1e-6
        log_prob = (noise * noise).mul_(-0.5).sub_(log_std).sub_(jac.log()).sum(
            -1
        ) - 0.5 * math.log(2 * math.pi) * self.act_dim
        action = torch.addcmul(self.center, s, self.scale)
        return action, log_prob, (inputs, t, std, s, one_minus_s2, jac, noise)

    def _actor_backward(self, d_action, d_logp, cache) -> None:
        inputs, t, std, s, one_minus_s2, jac, noise = cache
        d_logp = d_logp.unsqueeze(-1)
        du = (d_action + d_logp * 2 * s / jac).mul_(self.scale).mul_(one_minus_s2)
        d_log_std = (du * std * noise).sub_(d_logp)
        d_raw = d_log_std.mul_(1 - t * t).mul_(0.5 * (LOG_STD_MAX - LOG_STD_MIN))
        self.actor.backward(torch.cat([du, d_raw], -1), inputs)

    @torch.no_grad()
    def update(self, b: Batch, noise: torch.Tensor) -> None:
        """``b``'s tensors and ``noise`` (K, 2B, A) with the agents' axis first."""
        k, n = self.k, b.obs.shape[1]
        alpha = self.log_alpha.exp().unsqueeze(-1)  # (K, 1)
        next_a, next_logp, _ = self._act(b.next_obs, noise[:, :n])
        q_next, _ = self.critic_target(self._pairs(torch.cat([b.next_obs, next_a], -1)))
        soft_v = q_next.view(k, 2, n).amin(1).sub_(alpha * next_logp)
        target = torch.addcmul(b.reward, 1.0 - b.terminated, soft_v, value=self.cfg.gamma)
        q, inputs = self.critic(self._pairs(torch.cat([b.obs, b.action], -1)))
        d_q = (q.view(k, 2, n) - target.unsqueeze(1)).mul_(2.0 / n)
        self.critic.backward(d_q.view(2 * k, n, 1), inputs)
        self.critic_opt.step()

        pi, logp, cache = self._act(b.obs, noise[:, n:])
        x = torch.cat([b.obs, pi], -1)
        q_pi, inputs = self.critic(self._pairs(x))
        q_pi = q_pi.view(k, 2, n)
        d_qpi = torch.stack([q_pi[:, 0] <= q_pi[:, 1], q_pi[:, 0] > q_pi[:, 1]], 1)
        d_qpi = d_qpi.to(x.dtype).mul_(-1.0 / n)
        d_x = self.critic.backward(
            d_qpi.view(2 * k, n, 1), inputs, weight_grads=False, input_grad=True
        )
        d_x = d_x.view(k, 2, n, -1).sum(1)
        self._actor_backward(d_x[..., self.obs_dim :], (alpha / n).expand(k, n), cache)
        self.log_alpha.grad.copy_((logp + self.target_entropy).mean(-1).neg_())
        self.actor_opt.step()
        torch._foreach_lerp_(self._target_params, self._critic_params, self.cfg.tau)


def _stacked(batches: list[Batch]) -> Batch:
    """The batches of K runs as one, the runs' axis first (the labels are not needed here)."""
    parts = ("obs", "action", "reward", "next_obs", "terminated", "safety", "labelled")
    return Batch(*(torch.stack([getattr(b, name) for b in batches]) for name in parts))


def _least_ms(timed: dict[str, Callable[[], None]], rounds: int, calls: int) -> dict[str, float]:
    for fn in timed.values():
        for _ in range(5):
            fn()
    ms: dict[str, list[float]] = {k: [] for k in timed}
    for _ in range(rounds):
        for name, fn in timed.items():
            t0 = time.perf_counter()
            for _ in range(calls):
                fn()
            ms[name].append((time.perf_counter() - t0) / calls * 1e3)
    return {k: min(v) for k, v in ms.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--packs", default="1,2,4,8", help="pack sizes K to measure")
    ap.add_argument("--rounds", type=int, default=20)
    ap.add_argument("--calls", type=int, default=10, help="calls timed per round")
    ap.add_argument("--check", type=int, default=20, help="updates compared bit for bit")
    args = ap.parse_args()
    torch.set_num_threads(1)
    torch.set_flush_denormal(True)
    env = make_env("hopper", seed=0)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    low, high = env.action_space.low, env.action_space.high
    buffer = random_buffer(env, 5000, capacity=10_000)
    packs = [int(k) for k in args.packs.split(",")]
    kmax = max(packs)
    batches = [[buffer.sample(256) for _ in range(kmax)] for _ in range(4)]
    noise = torch.randn(4, kmax, 512, act_dim)

    # the same run alone or packed: the same weights after --check updates?
    torch.manual_seed(0)
    alone = [SAC(obs_dim, act_dim, low, high) for _ in range(kmax)]
    packed = PackedSAC(alone)
    for i in range(args.check):
        for k, agent in enumerate(alone):
            agent.update(batches[i % 4][k], diagnostics=False, noise=noise[i % 4, k])
        packed.update(_stacked(batches[i % 4]), noise[i % 4])
    same = compared = diff = 0.0
    for k, agent in enumerate(alone):
        for mine, theirs in zip(
            (*agent.actor.mlp.parameters(), *agent.critic.parameters()),
            (*packed.actor.parameters(), *packed.critic.parameters()),
            strict=True,
        ):
            part = theirs[k : k + 1] if mine.shape[0] == 1 else theirs[2 * k : 2 * k + 2]
            same, compared = same + bool(torch.equal(mine, part)), compared + 1
            diff = max(diff, float((mine - part).detach().abs().max()))
    print(f"CPU: {cpu_model()}  (1 thread, batch 256, Hopper-v5)")
    print(
        f"packed (K = {kmax}) against alone after {args.check} updates: {int(same)} of "
        f"{int(compared)} weight tensors bit-identical, largest difference {diff:.3g}"
    )

    def rest_of_step() -> None:  # what stays per run: the action, MuJoCo's step, the buffer
        nonlocal obs
        action = alone[0].act(obs)
        nxt, r, term, trunc, _ = env.step(action)
        buffer.add(obs, action, r, nxt, term)
        if term or trunc:
            buffer.finish_episode()
            nxt, _ = env.reset()
        obs = nxt
        buffer.sample(256)

    obs, _ = env.reset(seed=1)
    print(f"\n{'K':>3s}{'alone, ms/update':>18s}{'packed, ms/update':>19s}"
          f"{'update gain':>13s}{'step gain':>11s}")  # fmt: skip
    for k in packs:
        agents = [SAC(obs_dim, act_dim, low, high) for _ in range(k)]
        pack = PackedSAC(agents)
        stacked = [_stacked(bs[:k]) for bs in batches]
        step = iter(range(10**9))

        def each_alone(agents=agents, step=step) -> None:
            i = next(step) % 4
            for j, agent in enumerate(agents):
                agent.update(batches[i][j], diagnostics=False, noise=noise[i, j])

        def all_packed(pack=pack, stacked=stacked, k=k, step=step) -> None:
            i = next(step) % 4
            pack.update(stacked[i], noise[i, :k])

        t = _least_ms({"alone": each_alone, "packed": all_packed, "rest": rest_of_step},
                      args.rounds, args.calls)  # fmt: skip
        per_alone, per_packed = t["alone"] / k, t["packed"] / k
        step_gain = (t["rest"] + per_alone) / (t["rest"] + per_packed)
        print(f"{k:3d}{per_alone:18.2f}{per_packed:19.2f}{per_alone / per_packed:12.2f}x"
              f"{step_gain:10.2f}x")  # fmt: skip
    print(f"(the rest of a step, per run: {t['rest']:.2f} ms; neither side computes the training "
          "scalars, which add about 1%)")  # fmt: skip


if __name__ == "__main__":
    main()
