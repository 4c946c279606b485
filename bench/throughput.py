"""Environment steps per second of `safex train --algo sac` against Stable-Baselines3 SAC.

Identical work: Hopper-v5, batch 256, 256x256 networks, one gradient step per environment step,
lr 3e-4, 2 torch threads; both timed over the same number of steps after the same warm-up.
Prints steps/s of each and the ratio; unless --no-memory, also the peak memory of a Humanoid
run with a 1e6 buffer (filled, so every page of it is really held). With --rounds R the
measurements interleave, R rounds of each (the machine's slow spells hit all alike), and each
figure is the median with its range; with --against COMMIT each round also times that commit's
safex (a git worktree, this virtual environment), so that a change is read as the ratio of the
two in the same rounds.

    python bench/throughput.py [--steps 2000] [--warmup 1000] [--rounds 3] [--against COMMIT]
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
from pathlib import Path

PY = sys.executable


VARIANTS = {
    "sac": ["--algo", "sac"],
    "sac+safety": ["--algo", "sac", "--safety", "--safety-model", "MODEL"],
    "proto": ["--algo", "proto"],
    "l2e": ["--algo", "l2e"],
}


def safety_model(folder: Path) -> str:
    """A safety model pretrained briefly on random Hopper demonstrations (its speed is all that
    matters here: the network has the paper's size whatever it learned)."""
    from safex_cli.demonstrators import record_demos
    from safex_cli.safety.model import pretrain

    demos = record_demos("hopper", episodes=30, out=folder / "demos.h5", progress=False)
    return str(
        pretrain(
            demos, epochs=5, val_every=5, out=folder / "m" / "safety.pt", progress=False
        ).model_path
    )


def sb3_steps_per_second(steps: int, warmup: int, seed: int = 0) -> float:
    code = f"""
import time, torch, gymnasium as gym
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback
torch.set_num_threads(2)
class Clock(BaseCallback):
    def _on_step(self):
        if self.num_timesteps == {warmup}: self.t0 = time.perf_counter()
        return True
env = gym.make("Hopper-v5", max_episode_steps=500)
model = SAC("MlpPolicy", env, learning_rate=3e-4, buffer_size=1_000_000, batch_size=256,
            learning_starts={warmup}, train_freq=1, gradient_steps=1, seed={seed},
            policy_kwargs=dict(net_arch=[256, 256]), device="cpu")
clock = Clock()
model.learn({warmup + steps}, callback=clock)
print((time.perf_counter() - clock.t0) and {steps} / (time.perf_counter() - clock.t0))
"""
    out = subprocess.run([PY, "-c", code], capture_output=True, text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def safex_steps_per_second(
    steps: int,
    warmup: int,
    extra: list[str],
    seed: int = 0,
    settle: int = 300,
    code: Path | None = None,
) -> float:
    """Timed from the first episode end ``settle`` steps after the warm-up (so that a one-off
    compilation of the update is not counted) over ``steps`` more steps; ``code``: the tree
    whose safex runs (this one if None)."""
    env = None if code is None else {**os.environ, "PYTHONPATH": str(code)}
    with tempfile.TemporaryDirectory() as tmp:
        run = Path(tmp) / "run"
        cmd = [
            PY,
            "-m",
            "safex_cli",
            "train",
            "--task",
            "hopper",
            "--seed",
            str(seed),
            "--warmup-steps",
            str(warmup),
            "--max-env-steps",
            str(warmup + steps),
            "--episodes-per-phase",
            "100000",
            "--threads",
            "2",
            "--out",
            str(run),
            *extra,
        ]
        subprocess.run(cmd, check=True, capture_output=True, env=env)
        with open(run / "episodes.csv") as f:
            rows = list(csv.DictReader(f))
    first = next(r for r in rows if int(r["env_steps"]) >= warmup + settle)
    last = rows[-1]
    return (int(last["env_steps"]) - int(first["env_steps"])) / (
        float(last["wall_s"]) - float(first["wall_s"])
    )


def humanoid_peak_memory_gb() -> float:
    """Peak resident memory of a Humanoid run's process with a full 1e6-transition buffer."""
    code = """
import resource, numpy as np, torch
from safex_cli.agents.sac_fast import FastSAC as SAC
from safex_cli.config import SACConfig
from safex_cli.buffer import ReplayBuffer
from safex_cli.envs import make_env
torch.set_num_threads(2)
env = make_env("humanoid")
o, a = env.observation_space.shape[0], env.action_space.shape[0]
agent = SAC(o, a, env.action_space.low, env.action_space.high, SACConfig())
buf = ReplayBuffer(1_000_000, o, a)
for v in buf._np.values():   # touch every page, as a million real transitions would
    v.fill(1)
buf.size = buf.capacity
obs, _ = env.reset(seed=0)
for _ in range(200):
    act = agent.act(obs)
    nxt, r, te, tr, _ = env.step(act)
    buf.add(obs, act, r, nxt, te)
    obs = env.reset()[0] if te or tr else nxt
    agent.update(buf.sample(256))
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2)
"""
    out = subprocess.run([PY, "-c", code], capture_output=True, text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def spread(values: list[float]) -> str:
    """The median of a figure's rounds and their range."""
    if len(values) == 1:
        return f"{values[0]:7.2f}"
    return f"{statistics.median(values):7.2f} [{min(values):.2f}, {max(values):.2f}]"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--warmup", type=int, default=1000)
    ap.add_argument("--rounds", type=int, default=1, help="interleaved rounds of every figure")
    ap.add_argument("--against", metavar="COMMIT", help="also time this commit's safex")
    ap.add_argument("--json", type=Path, help="also write the figures here")
    ap.add_argument("--no-memory", action="store_true", help="skip the Humanoid memory check")
    ap.add_argument("--only", help="comma-separated variants, e.g. sac,sac+safety")
    args = ap.parse_args()
    from safex_cli.machine import cpu_id_text, cpu_identity, cpu_model

    print(f"CPU: {cpu_model()}, {cpu_id_text(cpu_identity())}")
    t = time.time()
    variants = {n: x for n, x in VARIANTS.items() if not args.only or n in args.only.split(",")}
    root = Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory() as tmp:
        model = safety_model(Path(tmp))
        trees: dict[str, Path | None] = {"": None}
        if args.against:
            where = Path(tmp) / "against"
            subprocess.run(["git", "-C", root, "worktree", "add", "-f", "--detach", where,
                            args.against], check=True, capture_output=True)  # fmt: skip
            trees[f" {args.against}"] = where
        rounds: dict[str, list[float]] = {}
        try:
            for r in range(args.rounds):
                rounds.setdefault("sb3", []).append(sb3_steps_per_second(args.steps, args.warmup))
                for name, extra in variants.items():
                    extra = [model if x == "MODEL" else x for x in extra]
                    for label, code in trees.items():
                        sps = safex_steps_per_second(args.steps, args.warmup, extra, code=code)
                        rounds.setdefault(name + label, []).append(sps)
                print(f"round {r + 1} of {args.rounds} ({time.time() - t:.0f} s)", flush=True)
        finally:
            if args.against:
                subprocess.run(["git", "-C", root, "worktree", "remove", "--force", where],
                               capture_output=True)  # fmt: skip
    sb3 = rounds["sb3"]
    print(f"Stable-Baselines3 SAC : {spread(sb3)} steps/s")
    for name, sps in rounds.items():
        if name == "sb3":
            continue
        ratios = [s / b for s, b in zip(sps, sb3, strict=True)]
        line = f"safex {name:16s}: {spread(sps)} steps/s   ratio to SB3 {spread(ratios)}x"
        if args.against and not name.endswith(args.against):
            before = rounds[f"{name} {args.against}"]
            change = [a / b for a, b in zip(sps, before, strict=True)]
            line += f"   against {args.against} {spread(change)}x"
        base = "sac" + name[len(name.split(" ")[0]) :]  # plain SAC of the same tree
        if not name.startswith("sac ") and name != "sac" and base in rounds:
            cost = statistics.median(rounds[base]) / statistics.median(sps) - 1
            line += f"   cost per step vs sac {cost:+.0%}"
        print(line)
    mem = None if args.no_memory else humanoid_peak_memory_gb()
    if mem is not None:
        print(f"Humanoid, 1e6 buffer  : {mem:7.2f} GB peak resident memory (target 3.5 GB)")
    print(f"({time.time() - t:.0f} s)")
    if args.json:
        figures = {name: statistics.median(v) for name, v in rounds.items()}
        args.json.write_text(json.dumps({**figures, "humanoid_gb": mem}, indent=2))


if __name__ == "__main__":
    main()
