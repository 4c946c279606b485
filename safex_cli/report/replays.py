"""Whether two episode logs are one run's episodes, and the report's replay check.

Two logs are compared as text, row for row, in every column they share but the wall clock (no two
plays share a clock): two plays of one seed, on one CPU model and code that computes the same,
write the same cells. ``bench/repeat_run.py`` compares a published run with its first steps
played again on another machine. The report's replay check (``safex report --replays``) compares
each run's exploration phase with the published run whose exploration it plays again: an
experiment on the task phase (docs/results/paper-task) starts its runs from nothing, since a
finished exploration run keeps no checkpoint, so on the CPU model that made the published run its
exploration phase must repeat the published episodes; a run that differs is reported beside the
CPUs that made both, never dropped.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from safex_cli.algorithms import label
from safex_cli.errors import SafexError
from safex_cli.report.machines import UNKNOWN, Section, cpus_of
from safex_cli.report.metrics import Run, find_runs
from safex_cli.rounds import read_rounds

IGNORED = ("wall_s",)  # the clock: the one column two plays of a run cannot share


def text_log(path: Path) -> pd.DataFrame:
    """An ``episodes.csv`` as text (an empty cell as ""), its clock dropped: two logs are the
    same where their files' cells are."""
    try:
        log = pd.read_csv(path, dtype=str, keep_default_na=False)
    except (OSError, ValueError) as e:
        raise SafexError(f"{path} is damaged: not a CSV table ({type(e).__name__}).") from None
    return log.drop(columns=[c for c in IGNORED if c in log.columns])


@dataclass
class Difference:
    row: int  # the first row (episode) where the logs differ
    cells: dict[str, tuple[str, str]]  # each column that differs there: (first, second)


def first_difference(first: pd.DataFrame, second: pd.DataFrame) -> Difference | None:
    """The first row of their common rows where two text logs differ, in their common columns;
    None where every such cell is equal."""
    columns = [c for c in first.columns if c in second.columns]
    n = min(len(first), len(second))
    a = first[columns].head(n).reset_index(drop=True)
    b = second[columns].head(n).reset_index(drop=True)
    equal = a.eq(b).all(axis=1)
    if equal.all():
        return None
    row = int(equal.idxmin())
    return Difference(row, {c: (a.at[row, c], b.at[row, c]) for c in columns
                            if a.at[row, c] != b.at[row, c]})  # fmt: skip


def _cpu_text(cpus: set[tuple[str, str | None]]) -> str:
    return "; ".join(f"{name} [{ident}]" if ident else f"{name} [identity not recorded]"
                     for name, ident in sorted(cpus, key=str)) or UNKNOWN  # fmt: skip


def same_model(a: set[tuple[str, str | None]], b: set[tuple[str, str | None]]) -> str:
    """Whether two runs' phases ran on one CPU model: "yes" where every part of both ran on one
    name and one identity; "by name" where one name but an identity is not recorded somewhere
    (two models may share a name); "no" otherwise."""
    names, idents = {n for n, _ in a | b}, {i for _, i in a | b if i}
    if not a or not b or len(names) != 1 or len(idents) > 1:
        return "no"
    return "yes" if all(i for _, i in a | b) else "by name"


def _exploration(run: Run) -> pd.DataFrame:
    log = text_log(run.path / "episodes.csv")
    return log[log.phase == "explore"]


def replay_rows(
    runs: list[Run], root: Path, published_root: Path
) -> tuple[list[list[str]], list[str]]:
    """A row per run of ``runs`` (under ``root``): the CPUs that made its exploration phase and
    the published run's (of ``published_root``, its twin by task, algorithm, arm and seed),
    whether they are one model, and whether its exploration episodes are the published ones;
    and the notes of reading the published runs (those left out, the defaults read)."""
    published_runs, notes = find_runs(published_root)
    twins = {(r.task, r.algo, r.safety, r.seed): r for r in published_runs}
    rounds, published_rounds = read_rounds(root), read_rounds(published_root)
    rows = []
    for run in sorted(runs, key=lambda r: (r.task, r.algo, r.safety, r.seed)):
        name = f"{run.task} {label(run.algo, run.safety)} seed {run.seed}"
        n = int((run.log.phase == "explore").sum())
        mine = cpus_of(run, rounds, root, n)
        twin = twins.get((run.task, run.algo, run.safety, run.seed))
        if twin is None:
            rows.append([name, _cpu_text(mine), "no published run", "", "not compared"])
            continue
        theirs = cpus_of(twin, published_rounds, published_root, n)
        here, there = _exploration(run), _exploration(twin)
        if len(here) != len(there):
            result = f"not comparable: {len(here)} and {len(there)} exploration episodes"
        elif (diff := first_difference(there, here)) is None:
            result = f"the same: all {n} exploration episodes"
        else:
            cells = ", ".join(f"{c} ({p} published, {h} here)" for c, (p, h) in diff.cells.items())
            result = f"differs from episode {diff.row} of {n}: {cells}"
        rows.append([name, _cpu_text(mine), _cpu_text(theirs), same_model(mine, theirs), result])
    return rows, [f"the published runs of --replays: {n}" for n in notes]


def replay_lines(
    runs: list[Run], root: Path, published_root: Path
) -> tuple[Section, list[str]]:
    """The report's section on the exploration phase played again (its table, and its finding:
    how many runs made on their published run's CPU model repeat its episodes), and the notes of
    reading the published runs."""
    if not Path(published_root).is_dir():
        raise SafexError(f"--replays {published_root} is not a folder of published runs.")
    rows, notes = replay_rows(runs, root, published_root)
    on_model = [r for r in rows if r[3] in ("yes", "by name")]
    differ = [r[0] for r in on_model if not r[4].startswith("the same")]
    summary = (
        f"- the exploration phase played again: {len(on_model) - len(differ)} of the "
        f"{len(on_model)} runs made on their published run's CPU model repeat its episodes"
    )
    if differ:
        summary += f"; differ: {', '.join(differ)}"
    if len(rows) > len(on_model):
        summary += (f"; {len(rows) - len(on_model)} on another CPU model or without a published "
                    "run are compared, not checked")  # fmt: skip
    lines = [
        "## The exploration phase played again",
        "",
        f"Each run's exploration phase against the published run it plays again ({published_root}"
        f"), every column of their logs but {', '.join(IGNORED)}: on the CPU model that made the "
        "published run, the same seed must repeat its episodes; a run that differs is reported "
        "here and kept in every table.",
        "",
        "| run | its exploration made on | the published run's | one CPU model | episodes |",
        "|---|---|---|---|---|",
        *["| " + " | ".join(row) + " |" for row in rows],
        "",
        summary,
        "",
    ]
    return Section(lines, [summary]), notes
