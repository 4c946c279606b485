"""Pretraining time: 1000 epochs on 90 Hopper demonstrations of 500 steps (target: 2 minutes).

The demonstrations are real Hopper-v5 states: a random policy with the unhealthy termination
switched off, so that every episode runs the full 500 steps (100 episodes, 10 for validation).

    python bench/pretrain.py [--epochs 1000]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import torch

from safex_cli.demos.record import run_episode
from safex_cli.demos.store import DemoWriter
from safex_cli.safety.model import pretrain


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--epochs", type=int, default=1000)
    args = ap.parse_args()
    torch.set_num_threads(2)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "hopper500.h5"
        env = gym.make("Hopper-v5", max_episode_steps=500, terminate_when_unhealthy=False)
        env.action_space.seed(0)
        with DemoWriter(path, {"env_id": "Hopper-v5", "task": "hopper", "source": "bench"}) as w:
            for k in range(100):
                w.append(run_episode(env, lambda obs: env.action_space.sample(), seed=k))
        t = time.perf_counter()
        r = pretrain(
            path,
            epochs=args.epochs,
            val_every=100,
            val_episodes=10,
            out=Path(tmp) / "m" / "safety.pt",
        )
        dt = time.perf_counter() - t
    print(
        f"pretraining {args.epochs} epochs on 90 x 500 Hopper states: {dt:.1f} s "
        f"(target 120 s); best validation loss {r.best_val_loss:.2e} at epoch {r.best_epoch}"
    )


if __name__ == "__main__":
    main()
