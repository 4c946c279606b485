"""Does ``torch.compile`` pay in a grid run? Its cost per process and per run, its gain per step.

A grid worker is one process with one thread that runs one run after another. This measures, in
fresh processes: the eager update's time; the compiled update's first call (the compile) and its
steady time; the first call of a second agent's compiled update in the same process (what each
further run in a worker pays); and whether the compiled update gives the eager update's weights
bit for bit (if not, a compiled run's episodes differ from an eager one's). It runs twice, the
second time with Inductor's on-disk cache already filled by the first, as a second worker or a
second grid on the machine would find it. The break-even is the number of updates after which a
run's compile has paid for itself.

    python bench/compile.py [--updates 300]
    python bench/compile.py --runs sac,proto,l2e [--episodes 60]

``--runs`` times runs instead, as a grid worker makes them: each algorithm's exploration phase
on Hopper (where Proto's and L2E's modules learn; the task phase is SAC's) with the medium
profile's settings, one thread, eager and compiled (the modules stay eager in a compiled run),
in one process each: its steps per second after the warm-up, from its own ``episodes.csv``, and
its wall time, the compile included.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))


def measure(updates: int) -> dict:
    """One process's figures (run in a child)."""
    import torch

    from safex_cli.agents.sac_fast import FastSAC as SAC
    from safex_cli.buffer import random_buffer
    from safex_cli.envs import make_env

    torch.set_num_threads(1)
    torch.set_flush_denormal(True)
    env = make_env("hopper", seed=0)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    low, high = env.action_space.low, env.action_space.high
    buffer = random_buffer(env, 5000, capacity=6000)
    batches = [buffer.sample(256) for _ in range(8)]
    noise = torch.randn(8, 512, act_dim)

    def agent() -> SAC:
        torch.manual_seed(0)
        return SAC(obs_dim, act_dim, low, high)

    def first_call_s(update) -> float:
        t0 = time.perf_counter()
        update(batches[0], noise=noise[0])
        return time.perf_counter() - t0

    eager, compiled = agent(), agent()
    compiled_update = torch.compile(compiled.update)
    out = {"compile_s": first_call_s(compiled_update)}
    eager.update(batches[0], noise=noise[0])
    for i in range(1, 20):  # the same 20 updates on both: the same weights?
        eager.update(batches[i % 8], noise=noise[i % 8])
        compiled_update(batches[i % 8], noise=noise[i % 8])
    pairs = zip(eager.critic.parameters(), compiled.critic.parameters(), strict=True)
    out["bit_identical"] = all(torch.equal(a, b) for a, b in pairs)
    second = agent()
    out["second_agent_s"] = first_call_s(torch.compile(second.update))

    def ms(update) -> float:
        best = float("inf")
        for _ in range(5):  # the least disturbed of five blocks
            t0 = time.perf_counter()
            for i in range(updates // 5):
                update(batches[i % 8], noise=noise[i % 8])
            best = min(best, (time.perf_counter() - t0) / (updates // 5) * 1e3)
        return best

    out["eager_ms"], out["compiled_ms"] = ms(eager.update), ms(compiled_update)
    return out


def run_rates(algo: str, compiled: bool, episodes: int) -> dict:
    """One whole run's learning steps per second (after the warm-up) and its wall time."""
    import csv

    from safex_cli.config import make_config
    from safex_cli.train import train

    cfg = make_config(
        "hopper", algo, False, 0, "medium", episodes_per_phase=episodes, threads=1,
        compile=compiled, checkpoint_every=10_000,
    )  # fmt: skip
    played = 0

    def exploration_only(agent, env_steps: int) -> bool:  # the phase where the modules learn
        nonlocal played
        played += 1
        return played >= episodes

    with tempfile.TemporaryDirectory() as out:
        train(cfg, out, progress=False, on_episode=exploration_only)
        with open(os.path.join(out, "episodes.csv")) as f:
            rows = list(csv.DictReader(f))
    wall = [float(r["wall_s"]) for r in rows]
    steps = [int(r["env_steps"]) for r in rows]
    first = next((i for i, s in enumerate(steps) if s > cfg.warmup_steps + 500), len(steps) - 1)
    if first >= len(steps) - 2:  # the compile's first updates are 500 steps behind it by then
        raise SystemExit(f"{episodes} episodes end too soon after the warm-up: raise --episodes")
    rate = (steps[-1] - steps[first]) / (wall[-1] - wall[first])
    return {"steps_per_s": rate, "wall_s": wall[-1], "steps": steps[-1]}


def child(args: list[str], env: dict[str, str] | None = None) -> dict:
    """Run this file in a fresh process with ``args`` and read the JSON line it prints last."""
    env = {**os.environ, **(env or {}), "PYTHONPATH": os.path.dirname(HERE)}
    out = subprocess.run(
        [sys.executable, __file__, *args], env=env, capture_output=True, text=True, check=True
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--updates", type=int, default=300, help="updates timed per variant")
    ap.add_argument("--runs", default="", help="algorithms whose whole runs to time: sac,proto")
    ap.add_argument("--episodes", type=int, default=60, help="episodes of each timed run")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--child-run", default="", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(measure(args.updates)))
        return
    if args.child_run:
        algo, mode = args.child_run.split(":")
        print(json.dumps(run_rates(algo, mode == "compiled", args.episodes)))
        return
    from safex_cli.machine import cpu_model

    if args.runs:
        print(f"CPU: {cpu_model()}  (1 thread, Hopper-v5, medium, {args.episodes} episodes)")
        for algo in args.runs.split(","):
            # a fresh process each, as a grid worker is
            e, c = (
                child(["--child-run", f"{algo}:{mode}", "--episodes", str(args.episodes)])
                for mode in ("eager", "compiled")
            )
            print(
                f"{algo}: eager {e['steps_per_s']:.1f} steps/s, compiled {c['steps_per_s']:.1f} "
                f"({c['steps_per_s'] / e['steps_per_s']:.2f}x) after the warm-up; whole run "
                f"{e['wall_s']:.0f} s eager ({e['steps']} steps), {c['wall_s']:.0f} s compiled "
                f"({c['steps']} steps)"
            )
        return

    print(f"CPU: {cpu_model()}  (1 thread, batch 256, Hopper-v5, SAC update)")
    with tempfile.TemporaryDirectory() as cache:
        for label in ("empty Inductor cache", "cache filled by the first process"):
            r = child(
                ["--child", "--updates", str(args.updates)], {"TORCHINDUCTOR_CACHE_DIR": cache}
            )
            saved = r["eager_ms"] - r["compiled_ms"]
            even = r["compile_s"] * 1e3 / saved if saved > 0 else float("inf")
            print(
                f"{label}: compile {r['compile_s']:.1f} s, a second agent's "
                f"{r['second_agent_s']:.1f} s; eager {r['eager_ms']:.2f} ms/update, "
                f"compiled {r['compiled_ms']:.2f} "
                f"({r['eager_ms'] / r['compiled_ms']:.2f}x); pays after {even:,.0f} updates; "
                f"bit-identical to eager: {r['bit_identical']}"
            )


if __name__ == "__main__":
    main()
