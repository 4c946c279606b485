"""The first published ablation runs (one generator for everything, before common random
numbers) re-analysed with docs/statistics.md's methods, from the per-run summaries committed
beside them (each folder's runs.csv):

    .venv/bin/python docs/results/reanalyse.py

writes ablations/reanalysis.md (Dunnett's many-to-one test of the six readings against the
shared plain runs). The medium experiment, rerun under common random numbers, is published
from its committed runs (docs/results/medium/regenerate.sh).
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from safex_cli.report.stats import compare_arms

HERE = Path(__file__).parent
ABLATIONS = ["reference", "frozen", "random-demos", "longer-demonstrator",
             "expert-demonstrator", "c100"]  # fmt: skip


def ablations() -> str:
    runs = {name: pd.read_csv(HERE / "ablations" / name / "runs.csv") for name in ABLATIONS}
    baseline = runs["reference"][~runs["reference"].safety]  # the 5 plain runs all share
    arms = {name: r[r.safety] for name, r in runs.items()}
    result = compare_arms(baseline, arms)
    lines = [
        "| reading | change [95% simultaneous] | adjusted p |",
        "|---|---|---|",
    ]
    for _, r in result.iterrows():
        lines.append(f"| {r.arm} | {r.change_pct:+.1f}% [{r.low:+.1f}%, {r.high:+.1f}%] "
                     f"| {r.p_adjusted:.2f} |")  # fmt: skip
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    (HERE / "ablations" / "reanalysis.md").write_text(ablations())
    print((HERE / "ablations" / "reanalysis.md").read_text())
