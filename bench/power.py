"""What the stopping rule can decide at the spreads an experiment's cells have shown: a statement
about the design, not about the plan (nothing of the rule changes because of it).

    .venv/bin/python bench/power.py [RUNS] [--experiments N]

RUNS is an experiment's published runs in rounds (default: docs/results/paper-explore/runs, its
``rule.json`` the rule). For each declared cell with a look, the spread (standard deviation) of
its seeds' log ratios at that look; then, at that spread, for normal per-seed log ratios: the
half-width of the rule's interval at each look (in % of the change, at the spread alone), and on
N simulated cells (seeded) of no true change and of the paper's change, the share ending in each
decision and the mean seeds per arm used, as docs/statistics.md's power table gives them.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from safex_cli.report.metrics import find_runs, per_run_table  # noqa: E402
from safex_cli.report.sequential import DECISIONS, cell_looks, read_rule, simulate  # noqa: E402
from safex_cli.report.stats import paper_change  # noqa: E402

SEED = 20261224


def spreads(runs_dir: Path) -> tuple[object, dict[str, tuple[int, float]]]:
    """The rule and, per declared cell with a look, (seeds at its look, sd of the log ratios)."""
    rule = read_rule(runs_dir)
    if rule is None:
        sys.exit(f"{runs_dir} has no rule.json: it is not an experiment in rounds.")
    per_run = per_run_table(find_runs(runs_dir)[0])
    looks = cell_looks(rule, per_run, paper_change)
    out = {}
    for cell, look in looks.items():
        if look is None:
            continue
        algo, task = cell.split("/", 1)
        rows = per_run[(per_run.algo == algo) & (per_run.task == task) & (per_run.seed < look.n)]
        arms = [rows[rows.safety == s].set_index("seed").exp_length for s in (False, True)]
        ratios = np.log(arms[1] / arms[0]).dropna()
        out[cell] = (look.n, float(ratios.std(ddof=1)))
    return rule, out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("runs", type=Path, nargs="?",
                        default=ROOT / "docs/results/paper-explore/runs")  # fmt: skip
    parser.add_argument("--experiments", type=int, default=20_000)
    args = parser.parse_args()
    rule, seen = spreads(args.runs)
    m = len(rule.cells)
    rng = np.random.default_rng(SEED)
    print(f"rule: looks {rule.looks}, {m} cells, margin +-{rule.margin_pct:g}%, level {rule.level}")
    print()
    head = " | ".join(f"half-width at {n}" for n in rule.looks)
    print(f"| cell | its look | spread | paper | {head} | true change | "
          + " | ".join(DECISIONS) + " | seeds |")  # fmt: skip
    print("|---|---|---|---|" + "---|" * (len(rule.looks) + 1 + len(DECISIONS)) + "---|")
    for cell, (n_seen, sd) in seen.items():
        algo, task = cell.split("/", 1)
        paper = paper_change(algo, task)
        widths = " | ".join(
            f"+-{100 * math.expm1(rule.critical(n) * sd / math.sqrt(n)):.1f}%" for n in rule.looks
        )
        for label, truth in (("0", 0.0), ("the paper's", math.log1p(paper / 100))):
            # this cell at the spread it showed, among m cells (the family's split)
            d = truth + sd * rng.standard_normal((args.experiments, 1, rule.looks[-1]))
            sim = simulate(rule, d, [paper])
            shares = " | ".join(
                f"{(sim.decision[:, 0] == k).mean():.2f}" for k in range(len(DECISIONS))
            )
            print(f"| {cell} | {n_seen} | {sd:.4f} | {paper:+.1f}% | {widths} | {label} | "
                  f"{shares} | {sim.seeds[:, 0].mean():.1f} |")  # fmt: skip


if __name__ == "__main__":
    main()
