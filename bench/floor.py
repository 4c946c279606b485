"""What the safety model, Proto and L2E cost per training step, and the least they *could* cost.

Each module's cost is measured in one process on real Hopper-v5 transitions, at batch 256 and the
network sizes of docs/design.md, interleaved with plain SAC over many short rounds; the least
disturbed round of each counts, since this machine's timing is noisy. A training step is one
environment step (action, MuJoCo step, buffer write) plus one update, so a module's cost per step
is the time it adds over a plain SAC step.

The floor: every matrix product a module computes is recorded (a dispatch mode sees forward and
backward alike) and replayed alone, on fresh tensors of the same shapes and strides. That is the
module's arithmetic at the specified sizes with nothing between the products, so its time over a
SAC step bounds from below what the module can cost with this machine's BLAS. The same products
in bf16 (this CPU's AMX units) give the bound with mixed precision.

    python bench/floor.py [--rounds 30] [--calls 20] [--only safety,proto,l2e] [--products]
                          [--no-compile]
"""

from __future__ import annotations

import argparse
import itertools
import time
from collections.abc import Callable

import torch
from torch.utils._python_dispatch import TorchDispatchMode

from safex_cli.agents.base import learning_reward
from safex_cli.agents.sac_fast import FastSAC as SAC
from safex_cli.buffer import random_buffer
from safex_cli.config import RunConfig
from safex_cli.envs import make_env
from safex_cli.machine import cpu_model
from safex_cli.rewards import Rewards, reward_step, training_step
from safex_cli.safety.learner_fast import FastSafetyLearner, FastSafetyModel
from safex_cli.safety.shaping import SafetyShaping

aten = torch.ops.aten
MATRIX_PRODUCTS = {
    getattr(op, overload)
    for op in (aten.mm, aten.addmm, aten.bmm, aten.baddbmm)
    for overload in ("default", "out")
}
TARGETS = {"safety": 0.10, "proto": 0.30, "l2e": 0.30}  # the targets set for these modules


class RecordProducts(TorchDispatchMode):
    """Remembers (op, shapes and strides of the tensor arguments, other arguments) of every
    matrix product dispatched while it is active."""

    def __init__(self):
        super().__init__()
        self.calls: list[tuple] = []

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        if func in MATRIX_PRODUCTS:

            def spec(a):
                return (a.shape, a.stride()) if isinstance(a, torch.Tensor) else a

            self.calls.append(
                (func, [spec(a) for a in args], {k: spec(v) for k, v in kwargs.items()})
            )
        return func(*args, **kwargs)


def fresh(shape: torch.Size, stride: tuple[int, ...], dtype: torch.dtype) -> torch.Tensor:
    """Random values laid out like the recorded argument (broadcast strides of 0 included)."""
    extent = 1 + sum((n - 1) * st for n, st in zip(shape, stride, strict=True))
    return torch.randn(extent, dtype=dtype).as_strided(shape, stride)


def replayer(calls: list[tuple], dtype: torch.dtype) -> Callable[[], None]:
    """A function that computes the recorded products again on fresh tensors of ``dtype``."""
    prepared = []
    for func, spec, kwargs in calls:

        def make(s):
            return fresh(*s, dtype) if isinstance(s, tuple) else s

        prepared.append((func, [make(s) for s in spec], {k: make(v) for k, v in kwargs.items()}))

    def run() -> None:
        for func, args, kwargs in prepared:
            func(*args, **kwargs)

    return run


def product_shape(call: tuple) -> tuple[str, int]:
    """'(B x) M x K x N' of a recorded product, and its FLOPs."""
    func, spec, _ = call
    first = (
        1
        if func in (aten.addmm.default, aten.addmm.out, aten.baddbmm.default, aten.baddbmm.out)
        else 0
    )
    a, b = spec[first][0], spec[first + 1][0]
    batch = a[0] if len(a) == 3 else 1
    m, k, n = a[-2], a[-1], b[-1]
    text = (f"{batch} x " if len(a) == 3 else "") + f"{m} x {k} x {n}"
    return text, 2 * batch * m * k * n


def per_call_ms(fn: Callable[[], object], calls: int) -> float:
    t0 = time.perf_counter()
    for _ in range(calls):
        fn()
    return (time.perf_counter() - t0) / calls * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--rounds", type=int, default=30)
    ap.add_argument("--calls", type=int, default=20, help="calls timed per round")
    ap.add_argument("--only", default="safety,proto,l2e", help="modules to measure")
    ap.add_argument(
        "--products", action="store_true", help="also time each module's products one by one"
    )
    ap.add_argument(
        "--compile",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="compile the updates, as the paper profile trains (default: on)",
    )
    args = ap.parse_args()
    modules = args.only.split(",")
    if unknown := set(modules) - set(TARGETS):
        ap.error(f"unknown module(s) {', '.join(sorted(unknown))}; choose from safety,proto,l2e")
    torch.set_num_threads(2)
    torch.set_flush_denormal(True)
    torch.manual_seed(0)

    # real Hopper transitions from a random policy, episodes closed so that states are labelled
    env = make_env("hopper")
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    low, high = env.action_space.low, env.action_space.high
    buffer = random_buffer(env, 5000, capacity=20_000)
    obs, _ = env.reset(seed=1)
    cpu = torch.device("cpu")
    batches = itertools.cycle([buffer.sample(256) for _ in range(args.calls)])
    next_batch = batches.__next__
    # per module: the reward function train.py builds (the exploration modules run outside the
    # compiled update, the safety transform inside it), and the module alone, as the SAC update
    # calls it (the floors are recorded from that)
    reward_fns: dict[str, Callable] = {"sac": reward_step}  # the environment's reward
    alone: dict[str, Callable] = {}
    for name in ("proto", "l2e"):
        if name in modules:
            cfg = RunConfig("hopper", "Hopper-v5", algo=name, compile=args.compile)
            rewards = Rewards(cfg, obs_dim, act_dim, cpu)
            reward_fns[name] = rewards.step  # exploring
            alone[name] = lambda b, m=rewards.explorer: learning_reward(m, b)[0]
    if "safety" in modules:
        safety = FastSafetyLearner(FastSafetyModel(obs_dim))
        reward_fns["safety"] = SafetyShaping(safety, torch.tensor(0.5))
        alone["safety"] = lambda b: safety.step(b.obs, b.safety, b.labelled)[0]
    agents = {name: SAC(obs_dim, act_dim, low, high) for name in reward_fns}
    steps = {name: training_step(a, reward_fns[name]) for name, a in agents.items()}
    updates = {name: torch.compile(s) if args.compile else s for name, s in steps.items()}

    def env_step() -> None:  # the rest of a training step, as train.py does it
        nonlocal obs
        act = agents["sac"].act(obs)
        nxt, r, term, trunc, _ = env.step(act)
        buffer.add(obs, act, r, nxt, term)
        if term or trunc:
            buffer.finish_episode()
            nxt, _ = env.reset()
        obs = nxt

    floors: dict[str, Callable[[], None]] = {}
    recorded: dict[str, list[tuple]] = {}
    for name, fn in alone.items():
        with RecordProducts() as rec:
            fn(next_batch())
        recorded[name] = rec.calls
        for dtype in (torch.float32, torch.bfloat16):
            floors[f"{name} {dtype}"] = replayer(rec.calls, dtype)
        print(f"{name:7s}: {len(rec.calls)} matrix products per update")

    def least(timed: dict[str, Callable[[], object]]) -> dict[str, float]:
        """ms per call of each, the least disturbed of interleaved rounds (the machine's slow
        spells hit all alike)."""
        for fn in timed.values():  # warm up (and compile) every path
            for _ in range(20):
                fn()
        ms: dict[str, list[float]] = {k: [] for k in timed}
        for _ in range(args.rounds):
            for name, fn in timed.items():
                ms[name].append(per_call_ms(fn, args.calls))
        return {k: min(v) for k, v in ms.items()}

    print(f"CPU: {cpu_model()}")
    print(
        f"\n{'module':8s}{'SAC step':>10s}{'measured':>17s}{'floor fp32':>17s}{'floor bf16':>17s}"
    )
    for name in modules:  # one module at a time: a big one would disturb the others' rounds
        t = least(
            {
                "env": env_step,
                "sac": lambda: updates["sac"](next_batch()),
                name: lambda u=updates[name]: u(next_batch()),
                "fp32": floors[f"{name} {torch.float32}"],
                "bf16": floors[f"{name} {torch.bfloat16}"],
            }
        )
        step = t["env"] + t["sac"]
        cost = [t[name] - t["sac"], t["fp32"], t["bf16"]]
        cells = "".join(f"{f'{c:.2f} ms {c / step:+.0%}':>17s}" for c in cost)
        print(f"{name:8s}{f'{step:.2f} ms':>10s}{cells}   (target {TARGETS[name]:+.0%})")
    if args.products:  # each product alone: its shape, its time in fp32 and bf16, its rate
        for name in modules:
            print(f"\n{name}: (batch x) M x K x N      fp32 us   bf16 us   fp32 GFLOPS")
            for call in recorded[name]:
                shape, flops = product_shape(call)
                t = least({d: replayer([call], d) for d in (torch.float32, torch.bfloat16)})
                us32, us16 = t[torch.float32] * 1e3, t[torch.bfloat16] * 1e3
                print(
                    f"  {call[0].__name__:18s}{shape:>18s}{us32:9.0f}{us16:10.0f}"
                    f"{flops / us32 / 1e3:12.0f}"
                )
    print(
        f"\n(extra time per training step over a plain SAC step, environment step and "
        f"{'compiled' if args.compile else 'eager'} update; each the least disturbed of "
        f"{args.rounds} interleaved rounds of {args.calls} calls)"
    )


if __name__ == "__main__":
    main()
