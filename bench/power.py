"""What the stopping rule can decide at the spreads an experiment's cells have shown: a statement
about the design, not about the plan (nothing of the rule changes because of it).

    .venv/bin/python bench/power.py [RUNS] [--experiments N]

RUNS is an experiment's published runs in rounds (default: docs/results/paper-explore/runs, its
``rule.json`` the rule). For each declared cell with a look, the spread (standard deviation) of
its seeds' log ratios at that look; then, at that spread, for normal per-seed log ratios: the
half-width of the rule's interval at each look (in % of the change, at the spread alone), and on
N simulated cells (seeded) of no true change and of the paper's change, the share ending in each
decision and the mean seeds per arm used, as docs/statistics.md's power table gives them.

    .venv/bin/python bench/power.py --grid GRID --spreads 0.05,0.3 --truths -10,0,-30

A declared experiment with no runs yet (GRID: its grid file, the rule it will run in rounds
under, e.g. docs/results/paper-task/grid.toml): the same shares for each of its cells at the
given spreads and true changes (in %), as docs/statistics.md gives them for the rule on Acc
Reward.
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
        arms = [rows[rows.safety == s].set_index("seed")[rule.metric] for s in (False, True)]
        ratios = np.log(arms[1] / arms[0]).dropna()
        out[cell] = (look.n, float(ratios.std(ddof=1)))
    return rule, out


def _shares(rule, d: np.ndarray, paper: float | None) -> str:
    """Each of the rule's decisions' share of simulated cells ``d``, and the mean seeds used."""
    sim = simulate(rule, d, [paper])
    shares = " | ".join(
        f"{(sim.decision[:, 0] == DECISIONS.index(k)).mean():.2f}" for k in rule.decisions
    )
    return f"{shares} | {sim.seeds[:, 0].mean():.1f} |"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("runs", type=Path, nargs="?",
                        default=ROOT / "docs/results/paper-explore/runs")  # fmt: skip
    parser.add_argument("--experiments", type=int, default=20_000)
    parser.add_argument("--grid", type=Path, help="a declared grid file: its rule, no runs read")
    parser.add_argument("--spreads", default="0.05,0.3", help="with --grid: per-seed spreads")
    parser.add_argument("--truths", default="-10,0,-30", help="with --grid: true changes in %%")
    args = parser.parse_args()
    rng = np.random.default_rng(SEED)
    if args.grid is not None:
        from safex_cli.grid import load_spec

        rule = load_spec(args.grid).rule
        if rule is None:
            sys.exit(f"{args.grid} declares no looks: it is not run in rounds.")
        seen = [(c, None, float(v)) for c in rule.cells for v in args.spreads.split(",")]
        truths = [(f"{t}%", math.log1p(float(t) / 100)) for t in args.truths.split(",")]
    else:
        rule, measured = spreads(args.runs)
        seen = [(cell, n, sd) for cell, (n, sd) in measured.items()]
        truths = None
    print(f"rule: looks {rule.looks}, {len(rule.cells)} cells, margin +-{rule.margin_pct:g}%, "
          f"level {rule.level}, on {rule.metric}, per look {rule.look_alpha:.4f}")  # fmt: skip
    print()
    head = " | ".join(f"half-width at {n}" for n in rule.looks)
    print(f"| cell | its look | spread | paper | {head} | true change | "
          + " | ".join(rule.decisions) + " | seeds |")  # fmt: skip
    print("|---|---|---|---|" + "---|" * (len(rule.looks) + 1 + len(rule.decisions)) + "---|")
    for cell, n_seen, sd in seen:
        algo, task = cell.split("/", 1)
        paper = None if rule.asks_cost else paper_change(algo, task)
        widths = " | ".join(
            f"+-{100 * math.expm1(rule.critical(n) * sd / math.sqrt(n)):.1f}%" for n in rule.looks
        )
        cases = truths or [("0", 0.0), ("the paper's", math.log1p(paper / 100))]
        for label, truth in cases:
            # this cell at the spread it showed, among the rule's cells (the family's split)
            d = truth + sd * rng.standard_normal((args.experiments, 1, rule.looks[-1]))
            shown = "-" if paper is None else f"{paper:+.1f}%"
            print(f"| {cell} | {n_seen or '-'} | {sd:.4f} | {shown} | {widths} | {label} | "
                  f"{_shares(rule, d, paper)}")  # fmt: skip


if __name__ == "__main__":
    main()
