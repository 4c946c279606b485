"""What the hand-written backend buys: each learner's plain module (``impl=reference``: autograd
and torch.optim) eager, the same under ``torch.compile``, and the hand-written backend
(``impl=auto``), per update and per whole run, in rounds interleaved so that the machine's drift
falls on every variant alike; each figure with its spread over the rounds.

    python bench/backends.py [--only sac,proto,l2e] [--rounds 5] [--updates 200]
                             [--episodes 40] [--no-compile] [--no-runs]

Per update: the SAC update with the learner's reward (Proto's and L2E's module learns inside it,
eager in every variant, as in a compiled run), one thread, batch 256, Hopper, on a buffer of
random transitions; each round times a block of ``--updates`` updates per variant (the compile
itself before the first round, not timed). Per run: the exploration phase of a medium-profile
Hopper run of ``--episodes`` episodes, in a fresh process per variant and round, as a grid
worker makes it: its steps per second after the warm-up, from its own ``episodes.csv``. The
rule it informs (docs/benchmarks.md): a hand-written backend is kept only where it beats the
compiled plain module by at least 1.2x on whole runs, beyond the rounds' spread.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
VARIANTS = (("plain", "reference", False), ("plain compiled", "reference", True),
            ("backend", "auto", False))  # fmt: skip


def updaters(algo: str, compiled: bool, updates: int) -> dict:
    """For each variant, a function that times ``updates`` updates (ms per update)."""
    import torch

    from safex_cli.agents.sac import SAC
    from safex_cli.backends import pick
    from safex_cli.buffer import random_buffer
    from safex_cli.config import make_config
    from safex_cli.envs import make_env
    from safex_cli.rewards import Rewards, training_step

    torch.set_num_threads(1)
    torch.set_flush_denormal(True)
    env = make_env("hopper")
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    low, high = env.action_space.low, env.action_space.high
    buffer = random_buffer(env, 5000, capacity=6000)
    batches = [buffer.sample(256) for _ in range(8)]
    out = {}
    for name, impl, compile_it in VARIANTS:
        if compile_it and not compiled:
            continue
        torch.manual_seed(0)
        cfg = make_config("hopper", algo, False, 0, "medium", {"impl": impl})
        agent = pick(SAC, impl)(obs_dim, act_dim, low, high, cfg.sac, batch_size=256)
        step = training_step(agent, Rewards(cfg, obs_dim, act_dim, "cpu").step)  # exploring
        update = torch.compile(step) if compile_it else step

        def block(agent=agent, update=update) -> float:
            t0 = time.perf_counter()
            for i in range(updates):
                noise = agent.update_noise(256)
                update(batches[i % 8], noise)
            return (time.perf_counter() - t0) / updates * 1e3

        block()  # the compile, the allocator's first sizes: before any round
        out[name] = block
    return out


def run_rate(algo: str, impl: str, compiled: bool, episodes: int) -> dict:
    """One exploration phase's learning steps per second after the warm-up (a fresh process)."""
    from safex_cli.config import make_config
    from safex_cli.train import train

    cfg = make_config(
        "hopper", algo, False, 0, "medium", {"impl": impl, "phases": "explore"},
        episodes_per_phase=episodes, threads=1, compile=compiled, checkpoint_every=10_000,
    )  # fmt: skip
    with tempfile.TemporaryDirectory() as out:
        train(cfg, out, progress=False)
        with open(os.path.join(out, "episodes.csv")) as f:
            rows = list(csv.DictReader(f))
    wall = [float(r["wall_s"]) for r in rows]
    steps = [int(r["env_steps"]) for r in rows]
    first = next((i for i, s in enumerate(steps) if s > cfg.warmup_steps + 500), len(steps) - 1)
    if first >= len(steps) - 2:
        raise SystemExit(f"{episodes} episodes end too soon after the warm-up: raise --episodes")
    return {"steps_per_s": (steps[-1] - steps[first]) / (wall[-1] - wall[first])}


def child(args: list[str]) -> dict:
    env = {**os.environ, "PYTHONPATH": os.path.dirname(HERE)}
    done = subprocess.run([sys.executable, __file__, *args], env=env, capture_output=True,
                          text=True, check=True)  # fmt: skip
    return json.loads(done.stdout.strip().splitlines()[-1])


def spread(values: list[float], unit: str) -> str:
    return f"{statistics.median(values):7.2f} {unit} [{min(values):.2f}, {max(values):.2f}]"


def paired(numerator: list[float], denominator: list[float]) -> str:
    """The ratio within each round (its variants ran one after another, so a drift of the
    machine between rounds cancels): its median and range over the rounds."""
    ratios = [n / d for n, d in zip(numerator, denominator, strict=True)]
    return (f"; paired by round {statistics.median(ratios):.2f}x "
            f"[{min(ratios):.2f}, {max(ratios):.2f}]")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--only", default="sac,proto,l2e", help="the learners, comma-separated")
    ap.add_argument("--rounds", type=int, default=5, help="interleaved rounds of every variant")
    ap.add_argument("--updates", type=int, default=200, help="updates a round times per variant")
    ap.add_argument("--episodes", type=int, default=40, help="episodes of each timed run")
    ap.add_argument("--no-compile", action="store_true", help="leave out the compiled variant")
    ap.add_argument("--no-runs", action="store_true", help="per update only, no whole runs")
    ap.add_argument("--child-run", default="", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child_run:
        algo, impl, compiled = args.child_run.split(":")
        print(json.dumps(run_rate(algo, impl, compiled == "1", args.episodes)))
        return
    from safex_cli.machine import cpu_model

    variants = [v for v in VARIANTS if not (v[2] and args.no_compile)]
    print(f"CPU: {cpu_model()}  (1 thread, batch 256, Hopper-v5; median [min, max] over "
          f"{args.rounds} interleaved rounds)")  # fmt: skip
    for algo in args.only.split(","):
        blocks = updaters(algo, not args.no_compile, args.updates)
        times: dict[str, list[float]] = {name: [] for name in blocks}
        for _ in range(args.rounds):
            for name, block in blocks.items():
                times[name].append(block())
        cells = "  ".join(f"{name} {spread(v, 'ms')}" for name, v in times.items())
        base = "plain compiled" if "plain compiled" in times else "plain"
        gain = statistics.median(times[base]) / statistics.median(times["backend"])
        print(f"{algo:6s} per update: {cells}  backend vs {base}: {gain:.2f}x"
              f"{paired(times[base], times['backend'])}")  # fmt: skip
        if args.no_runs:
            continue
        rates: dict[str, list[float]] = {name: [] for name, _, _ in variants}
        for _ in range(args.rounds):
            for name, impl, compiled in variants:
                spec = f"{algo}:{impl}:{int(compiled)}"
                rates[name].append(child(["--child-run", spec, "--episodes", str(args.episodes)])
                                   ["steps_per_s"])  # fmt: skip
        cells = "  ".join(f"{name} {spread(v, 'steps/s')}" for name, v in rates.items())
        gain = statistics.median(rates["backend"]) / statistics.median(rates[base])
        beyond = min(rates["backend"]) > max(rates[base])
        print(f"{algo:6s} per run:    {cells}  backend vs {base}: {gain:.2f}x"
              f"{' (beyond the spread)' if beyond else ' (within the spread)'}"
              f"{paired(rates['backend'], rates[base])}")  # fmt: skip


if __name__ == "__main__":
    main()
