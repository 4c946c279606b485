"""summary.md: one row per ablation of the readings the paper leaves open, from the committed
runs and comparison beside this file, with the demonstrations each safety model was pretrained
on (read from data/demos, so run it where they were recorded).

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
    "reference": (
        "the readings of the medium profile (the medium experiment's Hopper runs)",
        "data/demos/medium/hopper.h5",
    ),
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
    """Mean predicted safety of the exploration phase's states over the arm's committed safety
    runs (what multiplies the reward: r * (1 + alpha * safety))."""
    runs = sorted((HERE / name / "runs" / "hopper" / "sac+safety").glob("seed-*"))
    logs = [pd.read_csv(p / "episodes.csv") for p in runs]
    return float(np.mean([v[v.phase == "explore"].mean_safety.mean() for v in logs]))


def rank_corr(name: str) -> str:
    """Mean over the arm's safety runs of safety/rank_corr over the exploration phase: how well
    the model orders the agent's own states by how far they are from the end (1: as the
    labels do), with the smallest and largest run's; "" where the runs predate it."""
    values = []
    for run in sorted((HERE / name / "runs" / "hopper" / "sac+safety").glob("seed-*")):
        scalars, log = pd.read_csv(run / "scalars.csv"), pd.read_csv(run / "episodes.csv")
        if "safety/rank_corr" not in scalars:
            return ""
        switch = log[log.phase == "explore"].env_steps.iloc[-1]
        values.append(scalars[scalars.step <= switch]["safety/rank_corr"].mean())
    return f"{np.mean(values):.2f} ({min(values):.2f} to {max(values):.2f})"


def main() -> None:
    comparison = pd.read_csv(HERE / "comparison.csv").set_index("arm")
    rows = []
    for name, (what, demos) in ABLATIONS.items():
        if name not in comparison.index:
            rows.append(f"| {name} | {what} | not run yet | | | | | |")
            continue
        c = comparison.loc[name]
        demo = read_demos(ROOT / demos)
        lengths = [ep.length for ep in demo.episodes]
        returns = [ep.episode_return for ep in demo.episodes]
        top = max(float(ep.safety[0]) for ep in demo.episodes)
        mark = "**" if c.p_adjusted < 0.05 else ""
        rows.append(
            f"| {name} | {what} | {np.mean(lengths):.0f} / {np.mean(returns):.0f} / {top:.2f} "
            f"| {c.exp_length_baseline:.1f} -> {c.exp_length_arm:.1f} "
            f"| {mark}{c.change_pct:+.1f}%{mark} [{c.low:+.1f}%, {c.high:+.1f}%] "
            f"| {c.p_adjusted:.3f} | {mean_prediction(name):.3f} | {rank_corr(name)} |"
        )
    method = comparison.method.iloc[0]
    head = [
        "| ablation | safety runs differ in | demos: mean length / return / largest label "
        "| Exp. Length, SAC -> SAC+safety | change [95% simultaneous] | adjusted p "
        "| mean predicted safety, exploration | rank correlation, exploration |",
        "|---|---|---|---|---|---|---|---|",
    ]
    note = [
        "",
        f"Hopper-v5, medium profile (100 + 100 episodes, 300 warm-up steps), seeds "
        f"{int(comparison.seeds.min())} per arm. Every row compares its safety runs with the "
        "same plain SAC runs (the reference's, the medium experiment's Hopper runs); the "
        "statistics are comparison.md's ("
        + (
            "paired t tests of the per-seed log ratio, Holm-adjusted, intervals at the "
            "Bonferroni level"
            if method == "paired"
            else "Dunnett's many-to-one test on log lengths"
        )
        + "). Mean predicted safety: over the exploration phase's states of the safety runs, "
        "the factor of alpha in r * (1 + alpha * safety), alpha falling from 1 to 0. Rank "
        "correlation: safety/rank_corr over the exploration phase, the within-episode Spearman "
        "correlation of the prediction with -i on the agent's own episodes (1: the model orders "
        "them as the labels do), mean over seeds (smallest and largest seed's).",
        "",
    ]
    (HERE / "summary.md").write_text("\n".join(head + rows + note))
    print((HERE / "summary.md").read_text())


if __name__ == "__main__":
    main()
