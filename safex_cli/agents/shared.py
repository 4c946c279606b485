"""What the reward modules share, each as URLB's ``utils.py`` has it: the initialisation of its
networks (``weight_init``), the running mean and variance of a stream of batches (``RMS``) and
the distance of each point to its k-th nearest neighbour among others (Proto's queue, APT's
batch), in URLB's numerics.
"""

from __future__ import annotations

import torch
from torch import nn


def weight_init(m: nn.Module) -> None:
    """URLB's ``utils.weight_init`` for linear layers: orthogonal weights, zero biases."""
    if isinstance(m, nn.Linear):
        nn.init.orthogonal_(m.weight)
        if m.bias is not None:
            nn.init.zeros_(m.bias)


def track_mean_var(
    x: torch.Tensor, mean: torch.Tensor, var: torch.Tensor, count: torch.Tensor
) -> None:
    """URLB's ``utils.RMS.__call__`` on a batch ``x`` (B, ...): the running ``mean``, ``var``
    and ``count`` (buffers a module keeps in its state dict, the count from URLB's epsilon 1e-4,
    the variance from 1) move in place, Chan et al.'s parallel update."""
    n, bs = count, len(x)
    delta = x.mean(0) - mean
    total = n + bs
    var.copy_((var * n + x.var(0) * bs + delta.square() * n * bs / total) / total)
    mean.add_(delta * bs / total)
    count.add_(bs)


def distances(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Each row of ``x`` (B, D) to each row of ``y`` (N, D), (B, N), in URLB's numerics: the
    norm of the differences (``torch.norm(x[:, None] - y[None], dim=-1)``), without making the
    (B, N, D) tensor. ``torch.cdist``'s default switches to a matrix-product formula for large
    inputs, off from it by up to about 3e-3 (a point's distance to itself is not 0)."""
    return torch.cdist(x, y, compute_mode="donot_use_mm_for_euclid_dist")


def nearest(d: torch.Tensor, k: int) -> torch.Tensor:
    """The ``k`` smallest entries of each row of distances ``d`` (B, N), ascending, as URLB's
    ``topk(k, largest=False)``; ``k`` bounded by N (a batch can be as short as a few points)."""
    return d.topk(min(k, d.shape[1]), dim=1, largest=False).values
