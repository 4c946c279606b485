"""The paper's safety formula: how far a state is from the end of its episode, log-scaled.

``Safety(s_i) = log(N + eps - i) / log(N + eps) * N / C`` for i = 0..N-1; the final observation
s_N, on which no action was taken, gets 0. C is the episode cap, 500 for the paper's four
tasks ("the maximum length of their episodes"), and another environment's own step limit.
"""

from __future__ import annotations

import numpy as np

from safex_cli.envs import EPISODE_CAP, episode_cap

DEFAULT_EPS = 1e-10
DEFAULT_C = float(EPISODE_CAP)


def default_c(env_id: str) -> float:
    """The normalising constant C for an environment: its episode cap (500 for the paper's)."""
    return float(episode_cap(env_id))


def safety_labels(n: int, c: float = DEFAULT_C, eps: float = DEFAULT_EPS) -> np.ndarray:
    """Safety labels of the N+1 states of an episode of ``n`` transitions, as float32.

    Lies in [0, n / c]; the last entry (the final observation) is 0.
    """
    if n < 1:
        raise ValueError("an episode needs at least one transition")
    return safety_of_steps(np.arange(n + 1), np.full(n + 1, n), c, eps)


def safety_of_steps(
    step: np.ndarray, length: np.ndarray, c: float = DEFAULT_C, eps: float = DEFAULT_EPS
) -> np.ndarray:
    """Elementwise label of the state at index ``step`` of an episode of ``length`` transitions.

    Computed in float64 so that ``eps`` = 1e-10 survives the logarithm; ``step >= length`` is 0.
    """
    step = np.asarray(step, dtype=np.float64)
    length = np.asarray(length, dtype=np.float64)
    inside = step < length
    value = np.log(np.maximum(length + eps - step, eps)) / np.log(length + eps) * length / c
    return np.where(inside, value, 0.0).astype(np.float32)
