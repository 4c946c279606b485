"""How many of Proto's intrinsic rewards are exactly zero, with and without the batch's own
copies left out of its k-NN, on real Hopper-v5 states of the random policy.

Each batch queues one candidate per prototype (512) and is then scored against the queue. A state
picked by 3 or more prototypes is its own 3rd nearest neighbour unless those copies are left out
(``Proto(exclude_own_copies=True)``, safex's default): its reward is then 0 whatever its novelty.

    python bench/proto_zeros.py [--batches 50] [--batch-sizes 256,1024]
"""

from __future__ import annotations

import argparse

import torch

from safex_cli.agents.proto_fast import FastProto
from safex_cli.buffer import ReplayBuffer
from safex_cli.envs import make_env, random_transitions
from safex_cli.machine import cpu_model


def zero_fraction(
    buffer: ReplayBuffer, obs_dim: int, batch_size: int, exclude: bool, batches: int
) -> float:
    """Fraction of exact zeros over ``batches`` learning batches once the queue is full."""
    torch.manual_seed(0)
    proto = FastProto(obs_dim, exclude_own_copies=exclude)
    fill = len(proto.queue) // proto.protos.out_features
    zeros = total = 0
    for i in range(fill + batches):
        reward = proto.update(buffer.sample(batch_size))["reward"]
        if i >= fill:
            zeros += int((reward == 0).sum())
            total += len(reward)
    return zeros / total


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--batches", type=int, default=50, help="batches scored after the queue fills")
    ap.add_argument("--batch-sizes", default="256,1024", help="256 is safex's, 1024 URLB's")
    ap.add_argument("--steps", type=int, default=20_000, help="random-policy transitions")
    args = ap.parse_args()
    torch.set_num_threads(2)
    env = make_env("hopper")
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    buffer = ReplayBuffer(args.steps, obs_dim, act_dim)
    for *transition, ended in random_transitions(env, args.steps):
        buffer.add(*transition)
        if ended:
            buffer.finish_episode()
    print(f"CPU: {cpu_model()}; {args.steps} Hopper-v5 transitions of the random policy")
    print(f"{'batch':>6s}{'own copies kept':>18s}{'own copies left out':>22s}")
    for b in map(int, args.batch_sizes.split(",")):
        kept = zero_fraction(buffer, obs_dim, b, False, args.batches)
        left_out = zero_fraction(buffer, obs_dim, b, True, args.batches)
        print(f"{b:6d}{kept:18.2%}{left_out:22.2%}")
    print("(fraction of exactly-zero intrinsic rewards over the batches scored)")


if __name__ == "__main__":
    main()
