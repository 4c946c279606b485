"""Learning quality: safex SAC against Stable-Baselines3 SAC on Hopper-v5, same budget and seeds.

Both use the settings of docs/design.md (lr 3e-4, batch 256, 256x256, one update per step, learned
entropy) with the same warm-up; each trained policy is evaluated deterministically (10 episodes,
500-step cap). Prints the mean final return of each per seed and over seeds.

    python bench/learning.py [--steps 30000] [--warmup 5000] [--seeds 0,1]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

PY = sys.executable


def sb3_return(steps: int, warmup: int, seed: int) -> float:
    code = f"""
import torch, gymnasium as gym, numpy as np
from stable_baselines3 import SAC
torch.set_num_threads(2)
env = gym.make("Hopper-v5", max_episode_steps=500)
model = SAC("MlpPolicy", env, learning_rate=3e-4, buffer_size=1_000_000, batch_size=256,
            learning_starts={warmup}, train_freq=1, gradient_steps=1, seed={seed},
            policy_kwargs=dict(net_arch=[256, 256]), device="cpu")
model.learn({steps})
ev = gym.make("Hopper-v5", max_episode_steps=500)
rets = []
for k in range(10):
    obs, _ = ev.reset(seed=10_000 + k); done, total = False, 0.0
    while not done:
        obs, r, te, tr, _ = ev.step(model.predict(obs, deterministic=True)[0])
        total += r; done = te or tr
    rets.append(total)
print(np.mean(rets))
"""
    out = subprocess.run([PY, "-c", code], capture_output=True, text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def safex_return(steps: int, warmup: int, seed: int) -> float:
    from safex_cli.config import make_config
    from safex_cli.policies import evaluate, load_policy
    from safex_cli.train import train

    with tempfile.TemporaryDirectory() as tmp:
        cfg = make_config(
            "hopper",
            seed=seed,
            profile="paper",
            warmup_steps=warmup,
            max_env_steps=steps,
            episodes_per_phase=1_000_000,
        )
        train(cfg, Path(tmp) / "run", progress=False)
        return evaluate(load_policy(Path(tmp) / "run", deterministic=True), cfg.env_id, 10)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--steps", type=int, default=30_000)
    ap.add_argument("--warmup", type=int, default=5000)
    ap.add_argument("--seeds", default="0,1")
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    ours, theirs = [], []
    for seed in seeds:
        ours.append(safex_return(args.steps, args.warmup, seed))
        theirs.append(sb3_return(args.steps, args.warmup, seed))
        print(f"seed {seed}: safex {ours[-1]:8.1f}   Stable-Baselines3 {theirs[-1]:8.1f}")
    print(
        f"Hopper-v5, {args.steps} steps: safex {np.mean(ours):.1f} +- {np.std(ours):.1f}, "
        f"Stable-Baselines3 {np.mean(theirs):.1f} +- {np.std(theirs):.1f}"
    )


if __name__ == "__main__":
    main()
