"""The paper's safety formula: how far a state is from the end of its episode, log-scaled.

``Safety(s_i) = log(N + eps - i) / log(N + eps) * N / C`` for i = 0..N-1. C is the episode cap,
500 for the paper's four tasks ("the maximum length of their episodes"), and another
environment's own step limit. The final observation s_N, on which no action was taken, is read
one of two ways (the paper's tau = {s_0, ..., s_N} allows both; docs/design.md):

- ``zero`` (the default): s_N gets 0;
- ``formula``: s_N of a *terminated* episode gets the formula at i = N,
  ``log(eps) / log(N + eps) * N / C``, strongly negative (-0.98 for N = 97, -3.7 for N = 500): the
  one state that says "this is where it fell". At N = 1 that value is about -4.6e8 (the
  denominator is log(1 + eps), about eps), so the denominator is taken at N = 2 there:
  ``log(eps) / log(2 + eps) / C`` (-0.066 at C = 500). A truncated episode did not fall: its s_N
  gets 0 in both readings.
"""

from __future__ import annotations

import numpy as np

from safex_cli.tasks import EPISODE_CAP, episode_cap

DEFAULT_EPS = 1e-10
DEFAULT_C = float(EPISODE_CAP)


def default_c(env_id: str) -> float:
    """The normalising constant C for an environment: its episode cap (500 for the paper's)."""
    return float(episode_cap(env_id))


TERMINAL_LABELS = ("zero", "formula")


def terminal_label(n: int, c: float = DEFAULT_C, eps: float = DEFAULT_EPS) -> float:
    """The ``formula`` reading's label of the final observation of a terminated episode of
    ``n`` transitions (module docstring: the denominator at N = 2 for N = 1)."""
    return float(np.log(eps) / np.log(max(n, 2) + eps) * n / c)


def safety_labels(
    n: int,
    c: float = DEFAULT_C,
    eps: float = DEFAULT_EPS,
    terminal: str = "zero",
    terminated: bool = True,
) -> np.ndarray:
    """Safety labels of the N+1 states of an episode of ``n`` transitions, as float32.

    The first N lie in (0, n / c]; the last (the final observation) is 0, or under the
    ``formula`` reading of a terminated episode :func:`terminal_label`.
    """
    if n < 1:
        raise ValueError("an episode needs at least one transition")
    if terminal not in TERMINAL_LABELS:
        raise ValueError(f"terminal label reading {terminal!r}, not one of {TERMINAL_LABELS}")
    labels = safety_of_steps(np.arange(n + 1), np.full(n + 1, n), c, eps)
    if terminal == "formula" and terminated:
        labels[-1] = terminal_label(n, c, eps)
    return labels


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
