"""One sitting's share of a round: this round's runs of the named cells, on the committed models.

    python docs/results/paper-explore/sitting.py --config GRID --cells l2e/humanoid[,sac/idp]

`run.sh` calls it (with CELLS=...) in the pinned worktree, the pinned safex first on PYTHONPATH,
so every run is the pinned grid's own job: the same ``grid.plan``, ``grid.execute`` and
``grid.run_grid``. Two things differ from ``safex grid --config GRID``, both orchestration:

- **Only the named cells' runs start.** A run's checkpoint cannot be committed (its replay
  buffer alone is 1.3 to 1.8 GB in a finished SAC Humanoid run): it resumes in a later sitting
  only where the machine keeps its scratch space, which some have and some have not. So a
  sitting names the cells whose runs it can best spend its hours on, priced from the plain
  arm's measured lengths, never from the comparison. The other cells' runs wait for a later
  sitting; the rule, its family and its looks are unchanged.
- **The +safety runs take the committed models** (``models/``, restored by run.sh into
  ``data/models/<task>/``), which every round uses by the declaration. The grid would record the
  demonstrations again on a machine without them (they stay outside git) and pretrain again
  where the new file's digest differs; a model is made from its demonstrations once.

The tool does both itself now (``safex grid --only CELLS --models-dir DIR``, docs/grids.md); this
file serves the rounds pinned at a commit from before that, as this experiment's first is, and
goes when a round moves to a newer commit.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import safex_cli.grid as grid
from safex_cli.cli import _print_grid
from safex_cli.errors import SafexError
from safex_cli.report.sequential import cell_name


def restrict(spec: grid.GridSpec, cells: list[str]) -> None:
    """Make the grid module's round run the named cells' seeds only, on the committed models."""
    declared = [cell_name(algo, task) for task, algo in spec.pairs]
    unknown = [c for c in cells if c not in declared]
    if unknown:
        raise SafexError(f"{', '.join(unknown)}: not a cell of this grid ({', '.join(declared)}).")
    round_seeds = grid.round_seeds

    def named_cells_only(spec: grid.GridSpec):
        seeds, lines = round_seeds(spec)
        named = {(t, a): cell_name(a, t) in cells for t, a in seeds}
        waiting = [cell_name(a, t) for (t, a), s in seeds.items() if s and not named[(t, a)]]
        kept = {pair: (s if named[pair] else []) for pair, s in seeds.items()}
        if waiting:
            lines.append(f"this sitting starts {', '.join(cells)} only; {', '.join(waiting)} wait")
        return kept, lines

    def committed_models(spec: grid.GridSpec, progress: bool = True) -> dict[str, str]:
        models = {}
        for task in sorted({c.split("/", 1)[1] for c in cells}):
            model = Path("data/models") / task / "safety.pt"
            if not model.is_file():
                raise SafexError(f"{model} is missing: run.sh restores the committed models there.")
            models[task] = str(model)
        return models

    grid.round_seeds = named_cells_only
    grid.prepare_tasks = committed_models


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--config", type=Path, required=True)
    parser.add_argument("--cells", required=True, help="comma-separated algo/task cells")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    try:
        spec = grid.load_spec(args.config)
        restrict(spec, [c.strip() for c in args.cells.split(",") if c.strip()])
        return _print_grid(grid.run_grid(spec, "local", args.workers))
    except SafexError as e:
        print(f"error: {e}", file=sys.stderr)  # as safex itself says it
        return 2


if __name__ == "__main__":
    sys.exit(main())
