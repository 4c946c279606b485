"""summary.md: one row per ablation of the readings the paper leaves open, from the reports
beside this file, with the demonstrations each safety model was pretrained on.

    .venv/bin/python docs/results/ablations/summarise.py      (report.sh runs it)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from safex_cli.demos.store import read_demos

HERE = Path(__file__).parent
ROOT = HERE.parents[2]
ABLATIONS = {  # name: (what the safety runs read differently, their demonstrations)
    "reference": ("the readings of the medium profile", "data/demos/medium/hopper.h5"),
    "frozen": ("the pretrained model frozen (shaping.learn=false)", "data/demos/medium/hopper.h5"),
    "random-demos": (
        "demonstrations of the random policy",
        "data/demos/ablation-random-demos/hopper.h5",
    ),
    "longer-demonstrator": (
        "demonstrations of a SAC demonstrator trained 4x longer (20 000 steps)",
        "data/demos/ablation-longer-demonstrator/hopper.h5",
    ),
    "expert-demonstrator": (
        "demonstrations of a SAC demonstrator trained 20x longer (100 000 steps)",
        "data/demos/ablation-expert-demonstrator/hopper.h5",
    ),
    "c100": ("C = 100 instead of 500 (labels 5x larger)", "data/demos/ablation-c100/hopper.h5"),
}


def mean_prediction(name: str) -> float:
    """Mean predicted safety of the exploration phase's states, over the safety runs (what
    multiplies the reward: r * (1 + alpha * safety))."""
    logs = sorted((ROOT / "results/ablations" / name / "hopper/sac+safety").glob("seed-*"))
    values = [pd.read_csv(p / "episodes.csv") for p in logs]
    return float(np.mean([v[v.phase == "explore"].mean_safety.mean() for v in values]))


def safety_lengths(name: str) -> np.ndarray:
    runs = pd.read_csv(HERE / name / "runs.csv")
    return runs[runs.safety].sort_values("seed").exp_length.to_numpy()


def difference_ci(a: np.ndarray, b: np.ndarray, base: float, n: int = 5000) -> tuple:
    """Mean of ``a`` minus mean of ``b`` as % of ``base``, with a 95% bootstrap interval
    (seeds resampled within each group)."""
    rng = np.random.default_rng(0)
    da = rng.choice(a, (n, len(a))).mean(1) - rng.choice(b, (n, len(b))).mean(1)
    lo, hi = np.percentile(da, [2.5, 97.5]) / base * 100
    return (a.mean() - b.mean()) / base * 100, lo, hi


def main() -> None:
    rows = []
    ref = safety_lengths("reference")
    for name, (what, demos) in ABLATIONS.items():
        stats_file = HERE / name / "exploration_stats.csv"
        if not stats_file.exists():
            rows.append(f"| {name} | {what} | not run yet | | | | | | |")
            continue
        g = pd.read_csv(stats_file)
        g = g[(g.algo == "sac") & (g.task == "hopper")].iloc[0]
        demo = read_demos(ROOT / demos)
        lengths = [ep.length for ep in demo.episodes]
        returns = [ep.episode_return for ep in demo.episodes]
        top = max(float(ep.safety[0]) for ep in demo.episodes)
        vs_ref = ""
        if name != "reference":
            d, lo, hi = difference_ci(safety_lengths(name), ref, g.exp_length_plain)
            vs_ref = f"{d:+.1f} [{lo:+.1f}, {hi:+.1f}]"
        rows.append(
            f"| {name} | {what} | {np.mean(lengths):.0f} / {np.mean(returns):.0f} / {top:.2f} "
            f"| {g.exp_length_plain:.1f} -> {g.exp_length_safety:.1f} "
            f"| {g.change_pct:+.1f}% [{g.ci_low:+.1f}%, {g.ci_high:+.1f}%] "
            f"| {g.prob_improvement:.2f} [{g.poi_low:.2f}, {g.poi_high:.2f}] "
            f"| {vs_ref} | {mean_prediction(name):.3f} | {int(g.seeds)} |"
        )
    head = [
        "| ablation | safety runs differ in | demos: mean length / return / largest label "
        "| Exp. Length, SAC -> SAC+safety | change [95% CI] | P(improvement) [95% CI] "
        "| safety runs vs the reference's, points of SAC's length [95% CI] "
        "| mean predicted safety, exploration | seeds |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    note = [
        "",
        "Hopper-v5, medium profile (100 + 100 episodes, 300 warm-up steps), seeds 0-4. Every "
        "row compares its safety runs with the same 5 plain SAC runs (the reference's). "
        'Intervals: 95% bootstrap over seeds (5000 replicates). "vs the reference\'s" '
        "resamples the two groups of safety runs and is in percent of plain SAC's mean "
        "exploration length. Mean predicted safety: over the exploration phase's states of the "
        "safety runs, the factor of alpha in r * (1 + alpha * safety), alpha falling from 1 to 0.",
        "",
    ]
    (HERE / "summary.md").write_text("\n".join(head + rows + note))
    print((HERE / "summary.md").read_text())


if __name__ == "__main__":
    main()
