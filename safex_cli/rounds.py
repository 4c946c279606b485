"""Each round of an experiment's driver, recorded beside its runs (``rounds.csv``), for runs made by
a pinned commit whose ``provenance.json`` names no machine and records no stop.

A row per run that a round advanced: when the round started and stopped, the episodes in the run's
log before and after it (a resumed run replays from its last checkpoint, at most its
``checkpoint_every`` episodes before the first count), the commit it ran, the CPU (name and
identity) and the machine (its boot). The driver counts before its round and records after it:

    python -m safex_cli.rounds count RESULTS > BEFORE.json
    python -m safex_cli.rounds record RESULTS --before BEFORE.json --started T --commit C --out CSV
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import sys
from pathlib import Path

from safex_cli.errors import SafexError
from safex_cli.files import atomic_write, read_rows
from safex_cli.machine import cpu_id_text, cpu_identity, cpu_model, machine_id
from safex_cli.provenance import utc_now

ROUNDS_FILE = "rounds.csv"
COLUMNS = (
    "run", "started", "stopped", "episodes_before", "episodes_after", "commit", "cpu", "cpu_id",
    "machine",
)  # fmt: skip


def episode_counts(results: Path) -> dict[str, int]:
    """Each run's episodes so far, by its folder relative to ``results`` (rows of episodes.csv)."""
    counts = {}
    for log in sorted(Path(results).rglob("episodes.csv")):
        with open(log, newline="") as f:
            counts[str(log.parent.relative_to(results))] = max(sum(1 for _ in f) - 1, 0)
    return counts


def record(results: Path, before: dict[str, int], started: str, commit: str, out: Path) -> int:
    """Append to ``out`` a row for each run of ``results`` the round advanced (or began); returns
    how many. The file is rewritten whole and atomically, so it is never half-written (one
    driver per experiment writes it: run.sh's round)."""
    stopped = utc_now()
    rows = read_rounds(out.parent, out.name)
    now = episode_counts(results)
    cpu, ident, machine = cpu_model(), cpu_id_text(cpu_identity()), machine_id()
    added = [
        dict(zip(COLUMNS, (run, started, stopped, before.get(run, 0), after, commit, cpu, ident,
                           machine), strict=True))
        for run, after in now.items()
        if after != before.get(run, 0) or run not in before
    ]
    buf = io.StringIO()
    writer = csv.DictWriter(buf, COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows([*rows, *added])
    atomic_write(out, buf.getvalue())
    return len(added)


def read_rounds(folder: Path, name: str = ROUNDS_FILE) -> list[dict[str, str]]:
    """The rows of ``folder/rounds.csv`` (none where there is no such file); a damaged one is
    refused in one sentence."""
    path = Path(folder) / name
    rows = read_rows(path, COLUMNS)
    for i, row in enumerate(rows, start=2):
        if not (row["episodes_before"].isdigit() and row["episodes_after"].isdigit()):
            raise SafexError(f"{path}: line {i}'s episode counts are not whole numbers.")
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    count = sub.add_parser("count", help="print each run's episodes so far, as JSON")
    count.add_argument("results", type=Path)
    rec = sub.add_parser("record", help="append the runs this round advanced to a rounds file")
    rec.add_argument("results", type=Path)
    rec.add_argument("--before", type=Path, required=True, help="what 'count' printed")
    rec.add_argument("--started", required=True, help="when the round started (UTC)")
    rec.add_argument("--commit", required=True, help="the commit the round ran")
    rec.add_argument("--out", type=Path, required=True, help="the rounds file")
    args = parser.parse_args(argv)
    try:
        if args.command == "count":
            print(json.dumps(episode_counts(args.results)))
            return 0
        try:
            before = json.loads(args.before.read_text())
        except (OSError, ValueError):
            raise SafexError(f"{args.before} is not what 'count' printed.") from None
        n = record(args.results, before, args.started, args.commit, args.out)
        print(f"{args.out}: {n} run(s) of this round recorded")
        return 0
    except SafexError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
