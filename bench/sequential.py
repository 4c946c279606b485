"""safex's stopping rule against AdaStop (Mathieu et al. 2023, the `adastop` package: permutation
tests over interims) on the same simulated experiments, paired and unpaired: the share of
experiments that claim a change where there is none (error), that find a true change (power),
and the seeds per arm used. Long; not a test. Results in docs/statistics.md.

    python bench/sequential.py [--experiments 1000]

Both run three interims of 3 seeds per arm (safex's looks 3, 6, 9; AdaStop's n = 3, K = 3), at a
5% level, on one comparison. Each simulated seed's exploration lengths are
``100 exp(sigma g)`` (plain) and ``100 exp(mu + sigma g')`` (+safety), the g's correlated r: 0.9
where the arms share their random numbers (safex's paired design), 0 where they do not.
"""

from __future__ import annotations

import argparse
import math
import time
import warnings

import numpy as np

from safex_cli.machine import cpu_model
from safex_cli.report.sequential import (
    CHANGE,
    DECISIONS,
    EQUIVALENT,
    PAPER_EXCLUDED,
    StoppingRule,
    simulate,
)

LOOKS = (3, 6, 9)
SCENARIOS = [  # name, change in %, sigma of each arm's log length, arms' correlation
    ("Humanoid-like, no change, paired", 0.0, 0.02, 0.9),
    ("Hopper-like, no change, paired", 0.0, 0.2, 0.9),
    ("Hopper-like, +10%, paired", 10.0, 0.2, 0.9),
    ("Hopper-like, +60% (the paper's), paired", 60.0, 0.2, 0.9),
    ("Humanoid-like, no change, unpaired", 0.0, 0.02, 0.0),
    ("Hopper-like, no change, unpaired", 0.0, 0.2, 0.0),
    ("Hopper-like, +10%, unpaired", 10.0, 0.2, 0.0),
    ("Hopper-like, +60% (the paper's), unpaired", 60.0, 0.2, 0.0),
]


def lengths(rng, experiments: int, mu_pct: float, sigma: float, rho: float):
    shape = (experiments, LOOKS[-1])
    shared = rng.standard_normal(shape)
    g1, g2 = (math.sqrt(rho) * shared + math.sqrt(1 - rho) * rng.standard_normal(shape)
              for _ in range(2))  # fmt: skip
    return 100 * np.exp(sigma * g1), 100 * math.exp(math.log1p(mu_pct / 100)) * np.exp(sigma * g2)


def adastop_runs(plain: np.ndarray, safe: np.ndarray, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """AdaStop on each experiment: its decision ('equal', 'larger', 'smaller', 'continue') and
    the seeds per arm it used."""
    from adastop import MultipleAgentsComparator

    decisions, seeds = [], []
    for e in range(len(plain)):
        comparator = MultipleAgentsComparator(
            n=3, K=len(LOOKS), B=10_000, alpha=0.05, seed=seed + e
        )
        for n in LOOKS:
            comparator.partial_compare({"plain": plain[e, :n], "safe": safe[e, :n]}, verbose=False)
            if comparator.is_finished:
                break
        decisions.append(next(iter(comparator.decisions.values())))
        seeds.append(comparator.n_iters["plain"])
    return np.array(decisions), np.array(seeds)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--experiments", type=int, default=1000, help="per scenario")
    args = parser.parse_args()
    warnings.filterwarnings("ignore")
    rule = StoppingRule(LOOKS, ("cell",), margin_pct=10.0)
    print(f"{cpu_model()}; {args.experiments} experiments a scenario; looks {LOOKS}; 5% level")
    print("| scenario | safex: a change | equivalent | the paper's +60% excluded | seeds | "
          "AdaStop: a change | 'equal' | seeds |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    start = time.perf_counter()
    for k, (name, mu, sigma, rho) in enumerate(SCENARIOS):
        rng = np.random.default_rng(100 + k)
        plain, safe = lengths(rng, args.experiments, mu, sigma, rho)
        d = (np.log(safe) - np.log(plain))[:, None, :]
        sim = simulate(rule, d, [60.0])
        ours = sim.decision[:, 0]
        change = ours == DECISIONS.index(CHANGE)
        if mu > 0:  # power counts the right sign only
            change &= sim.low[:, 0] > 0
        theirs, their_seeds = adastop_runs(plain, safe, 1000 * k)
        their_change = theirs == "smaller" if mu > 0 else np.isin(theirs, ("smaller", "larger"))
        print(
            f"| {name} | {change.mean():.3f} | {(ours == DECISIONS.index(EQUIVALENT)).mean():.3f}"
            f" | {(ours == DECISIONS.index(PAPER_EXCLUDED)).mean():.3f} | {sim.seeds.mean():.2f} | "
            f"{their_change.mean():.3f} | "
            f"{(theirs == 'equal').mean():.3f} | {their_seeds.mean():.2f} |",
            flush=True,
        )
    print(f"({time.perf_counter() - start:.0f} s)")


if __name__ == "__main__":
    main()
