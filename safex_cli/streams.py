"""A run's randomness, one stream per purpose: common random numbers across arms.

Every random number a run draws comes from the stream of its purpose, each seeded from the run's
seed and the purpose's name alone. The plain and the +safety run of one seed therefore draw the
same numbers for everything the safety model does not itself consume (its initialisation has its
own stream): the same network initialisations, environment resets, warm-up actions, policy
noise, update noise, buffer samples and exploration-module draws. Where the safety model changes
nothing (``shaping.alpha_start=0``) the two runs are the same run; where it does, they differ
only through it, which is what makes a paired comparison by seed worth its name.

A run records the scheme in ``config.json`` (``"rng": "streams"``); the report pairs only runs
that do (``docs/statistics.md``).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import numpy as np
import torch

from safex_cli.config import RNG_SCHEME as SCHEME  # noqa: F401  (config.json's "rng")

PURPOSES = (
    "env",  # environment resets
    "warmup",  # uniform-random warm-up actions (numpy)
    "agent_init",  # SAC's networks
    "explorer_init",  # Proto's or L2E's networks
    "safety_init",  # the safety model's networks, before its weights are loaded
    "policy",  # the stochastic policy's noise when acting
    "update",  # the noise of SAC's update (next actions and the actor's actions)
    "explorer",  # the exploration module's own draws (Proto's queue candidates)
    "buffer",  # minibatch sampling
)
TORCH_STREAMS = ("policy", "update", "explorer")  # drawn as the run goes, kept in checkpoints


def stream_seed(seed: int, purpose: str) -> int:
    """The seed of one purpose's stream: from the run's seed and the purpose alone."""
    state = np.random.SeedSequence([seed, PURPOSES.index(purpose)]).generate_state(2, np.uint32)
    return int(state[0]) << 31 | int(state[1]) >> 1  # 62 bits: any torch or numpy seed


class Streams:
    """The generators of one run (see the module's text)."""

    def __init__(self, seed: int, device: torch.device | str = "cpu"):
        self.seed = seed
        self.torch = {
            p: torch.Generator(device=device).manual_seed(stream_seed(seed, p))
            for p in TORCH_STREAMS
        }

    def numpy(self, purpose: str) -> np.random.Generator:
        return np.random.default_rng(stream_seed(self.seed, purpose))

    @contextlib.contextmanager
    def building(self, purpose: str) -> Iterator[None]:
        """Build networks (whose initialisers draw from torch's global generator) from the
        purpose's stream, leaving the global generator as it was."""
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(stream_seed(self.seed, purpose))
            yield

    def state_dict(self) -> dict:
        return {p: g.get_state() for p, g in self.torch.items()}

    def load_state_dict(self, state: dict) -> None:
        for p, g in self.torch.items():
            g.set_state(state[p])
