"""Which published +safety runs the safety model's unguarded input normalisation may have
touched (docs/methods.md), from their committed logs alone, from the repository root:

    .venv/bin/python docs/results/normalisation_audit.py

A run is flagged where its largest prediction on its own states (``safety/pred_max`` in
scalars.csv) exceeds twice the largest label its model learned. That label is at least the
run's own longest episode / C, where the model learned alongside (it learns the agent's
labelled states), and at most the step cap / C (500 / C): flagged "surely" above twice the cap's
label, "maybe" between (the demonstrations' own largest label, not kept, decides).
"""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd

ROOT = Path("docs/results")
CAP = 500


def main() -> None:
    print("| cell | runs | largest pred_max | 2 x its own labels' largest | surely | maybe |")
    print("|---|---|---|---|---|---|")
    cells: dict[Path, list] = {}
    for cfg_path in sorted(ROOT.rglob("config.json")):
        run = cfg_path.parent
        cfg = json.loads(cfg_path.read_text())
        scalars = run / "scalars.csv"
        if not cfg.get("safety") or not scalars.exists():
            continue
        s = pd.read_csv(scalars)
        if "safety/pred_max" not in s:
            continue
        c = 100 if "c100" in str(run) else CAP  # the C=100 ablation labelled its demos so
        log = pd.read_csv(run / "episodes.csv")
        learns = cfg.get("shaping", {}).get("learn", True)
        own = log.length.max() / c if learns else 0.0
        pred = float(s["safety/pred_max"].max())
        cells.setdefault(run.parent, []).append((run.name, pred, own, CAP / c))
    for cell, runs in cells.items():
        surely = [name for name, pred, _, top in runs if pred > 2 * top]
        maybe = [name for name, pred, own, top in runs if 2 * own < pred <= 2 * top]
        print(
            f"| {cell.relative_to(ROOT)} | {len(runs)} | {max(r[1] for r in runs):.3f} | "
            f"{2 * max(r[2] for r in runs):.3f} | {', '.join(surely) or '-'} | "
            f"{', '.join(maybe) or '-'} |"
        )


if __name__ == "__main__":
    main()
