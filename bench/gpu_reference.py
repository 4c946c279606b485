"""The reference twin of SAC's update on a GPU: eager against ``torch.compile`` (CUDA graphs,
``mode="reduce-overhead"``), and the hand-written path beside them, per update at batch 256 on
Hopper-sized networks. Needs a CUDA device; without one it says so and exits 0 (this project's
machine has none, so its figures are not in docs/benchmarks.md).

    python bench/gpu_reference.py [--updates 2000]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from safex_cli.agents.sac import SAC as ReferenceSAC  # the plain module
from safex_cli.agents.sac_fast import FastSAC as SAC
from safex_cli.buffer import Batch


def batch(n: int, obs_dim: int, act_dim: int, device: str) -> Batch:
    g = torch.Generator().manual_seed(0)
    fields = dict(
        obs=torch.randn(n, obs_dim, generator=g),
        action=torch.rand(n, act_dim, generator=g) * 2 - 1,
        reward=torch.randn(n, generator=g),
        next_obs=torch.randn(n, obs_dim, generator=g),
        terminated=(torch.rand(n, generator=g) < 0.02).float(),
        safety=torch.zeros(n),
        labelled=torch.zeros(n),
    )
    return Batch(**{k: v.to(device) for k, v in fields.items()})


def per_update_ms(update, b: Batch, noise: torch.Tensor, updates: int) -> float:
    for _ in range(50):  # warm-up (and compilation)
        update(b, noise=noise)
    torch.cuda.synchronize()
    t0 = time.perf_counter()
    for _ in range(updates):
        update(b, noise=noise)
    torch.cuda.synchronize()
    return (time.perf_counter() - t0) / updates * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--updates", type=int, default=2000)
    args = ap.parse_args()
    if not torch.cuda.is_available():
        print("no CUDA device here: nothing to measure (run it where there is one)")
        return
    obs_dim, act_dim, n = 11, 3, 256
    low, high = -np.ones(act_dim), np.ones(act_dim)
    b = batch(n, obs_dim, act_dim, "cuda")
    noise = torch.randn(2 * n, act_dim, device="cuda")
    print(f"GPU: {torch.cuda.get_device_name()}, batch {n}, Hopper-sized networks")
    fast = SAC(obs_dim, act_dim, low, high, device="cuda", batch_size=n)
    print(f"  hand-written, eager:   {per_update_ms(fast.update, b, noise, args.updates):.3f} ms")
    ref = ReferenceSAC(obs_dim, act_dim, low, high, device="cuda", batch_size=n)
    print(f"  reference, eager:      {per_update_ms(ref.update, b, noise, args.updates):.3f} ms")
    ref = ReferenceSAC(obs_dim, act_dim, low, high, device="cuda", batch_size=n)
    compiled = torch.compile(ref.update, mode="reduce-overhead")
    print(f"  reference, compiled:   {per_update_ms(compiled, b, noise, args.updates):.3f} ms")


if __name__ == "__main__":
    main()
