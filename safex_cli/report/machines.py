"""Which code, CPU and machine made each run, and when: the report's "Code, CPUs and machines"
section (with every seed whose two arms ran on different CPU models, commits or machines) and the
experiment's sitting log (``sittings.md``), both generated from what the runs and their driver
recorded.

A run records a segment for each start in its ``provenance.json`` (safex's own code: from which
episode, when, the commit, the CPU's name and identity, the machine's boot, and where it stopped);
runs of a pinned commit from before that have their rounds recorded by the driver beside them
(``rounds.csv``, ``safex_cli.rounds``). What neither recorded is said to be unknown, never
guessed. A run that started again from nothing because its checkpoint was lost is named in the
experiment's ``lost.csv`` (run, the episodes lost, empty where they were not counted, and when it
was found lost); its cost is computed from the run's own clock (its published log's ``wall_s``
at that episode: the same seed plays the same episodes again).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import NamedTuple

from safex_cli.errors import SafexError
from safex_cli.files import read_rows
from safex_cli.machine import cpu_id_text
from safex_cli.report.metrics import Run
from safex_cli.rounds import ROUNDS_FILE, read_rounds

LOST_FILE = "lost.csv"
LOST_COLUMNS = ("run", "episodes_lost", "noted")
UNKNOWN = "not recorded"


class Section(NamedTuple):
    """A report section's lines, and its findings: the lines of it the results page repeats."""

    lines: list[str]
    findings: list[str]


def _rel(run: Run, root: Path) -> str:
    return str(run.path.relative_to(root))


def _cpu(seg: dict) -> str:
    """A segment's CPU: its name and, where recorded, its identity."""
    ident = seg.get("cpu_id")
    return f"{seg.get('cpu')}" + (f" [{cpu_id_text(ident)}]" if isinstance(ident, dict) else "")


def _made_by(run: Run, rounds: list[dict[str, str]], root: Path) -> tuple[set, set]:
    """The (commit, CPU) pairs and the machines that made ``run`` (UNKNOWN among them where a
    segment recorded none and no round of the driver covers it)."""
    rel = _rel(run, root)
    driven = [r for r in rounds if r["run"] == rel]
    cpus, machines = set(), set()
    for seg in run.provenance or []:
        cpus.add((str(seg.get("commit")), _cpu(seg)))
        machines.add(seg.get("machine") or UNKNOWN)
    for r in driven:
        machines.add(r["machine"] or UNKNOWN)
    if driven and any(seg.get("machine") is None for seg in run.provenance or []):
        # the driver's rounds name the machines of the segments that recorded none, but only of
        # the rounds it recorded: a run whose first rounds predate rounds.csv keeps UNKNOWN
        first = min(int(r["episodes_before"]) for r in driven)
        if first == 0:
            machines.discard(UNKNOWN)
    return cpus, machines


def cpus_of(run: Run, rounds: list[dict[str, str]], root: Path, below: int) -> set[tuple]:
    """The CPUs, as (name, identity or None where not recorded), that made the first ``below``
    episodes of ``run``'s log: its driver's rounds where it recorded any (a round from episode
    0 replaces all before it: the run started again), its own segments for the episodes before
    them."""
    rel = _rel(run, root)
    live: list[dict[str, str]] = []
    for r in sorted((r for r in rounds if r["run"] == rel), key=lambda r: r["started"]):
        start = int(r["episodes_before"])  # it rewrote the log from there on
        live = [x for x in live if int(x["episodes_before"]) < start] + [r]
    cpus = {(r["cpu"], r["cpu_id"] or None) for r in live if int(r["episodes_before"]) < below}
    first = min((int(r["episodes_before"]) for r in live), default=below)
    for seg in run.provenance or []:
        if int(seg.get("from_episode") or 0) < min(first, below):
            ident = seg.get("cpu_id")
            cpus.add((str(seg.get("cpu")), cpu_id_text(ident) if isinstance(ident, dict) else None))
    return cpus


def provenance_lines(runs: list[Run], root: Path) -> Section:
    """The report's section on which code, CPUs and machines made its runs: each commit and CPU
    with the run segments it ran, the runs that keep no provenance, and its findings: every seed
    whose two arms ran on different CPU models or commits, or on different machines, and how
    many runs' machines are not recorded (their pairing is weaker where they differ; nothing is
    biased)."""
    rounds = read_rounds(root)
    made: dict[tuple[str, str], int] = {}
    unknown = 0
    for r in runs:
        if r.provenance is None:
            unknown += 1
            continue
        for seg in r.provenance:
            key = (str(seg.get("commit") or "no git commit"), str(seg.get("cpu")))
            made[key] = made.get(key, 0) + 1
    lines = ["## Code, CPUs and machines", ""]
    for (commit, cpu), n in sorted(made.items()):
        lines.append(f"- {n} run segment{'s' if n > 1 else ''}: commit {commit[:12]}, {cpu}")
    if unknown:
        lines.append(
            f"- {unknown} runs keep no provenance (made before safex recorded it: the "
            "experiment's own pages say where they ran)"
        )
    arms: dict[tuple, dict[bool, Run]] = {}
    for r in runs:
        arms.setdefault((r.task, r.algo, r.seed), {})[r.safety] = r
    other_cpu, other_machine, not_known, no_provenance, compared = [], [], 0, 0, 0
    for (task, algo, seed), pair in sorted(arms.items()):
        if len(pair) < 2:
            continue
        if pair[False].provenance is None or pair[True].provenance is None:
            no_provenance += 1
            continue
        compared += 1
        (cpu0, m0), (cpu1, m1) = (_made_by(pair[arm], rounds, root) for arm in (False, True))
        name = f"{task} {algo} seed {seed}"
        if cpu0 != cpu1:
            other_cpu.append(name)
        if UNKNOWN in m0 | m1:
            not_known += 1
        elif m0 != m1:
            other_machine.append(name)
    unknown_pairs = (
        f"; {no_provenance} seed{'s' if no_provenance > 1 else ''} with both arms keep no "
        "provenance, so neither is known for them" if no_provenance else ""
    )
    cpu_line = "- arms of one seed on different CPU models or commits: " + (
        ", ".join(other_cpu) if other_cpu else
        f"none of the {compared} seeds with both arms' provenance" if compared else "none known"
    )  # fmt: skip
    machine_line = "- arms of one seed on different machines (boots): " + (
        ", ".join(other_machine) if other_machine else "none recorded"
    )
    if not_known:
        machine_line += (
            f"; the machines of {not_known} seed{'s' if not_known > 1 else ''} are not recorded "
            "(runs made before safex or its driver recorded the machine: the experiment's page "
            "says what is known of them)"
        )
    findings = [cpu_line + unknown_pairs, machine_line]
    return Section([*lines, *findings, ""], findings)


def read_lost(root: Path) -> list[dict[str, str]]:
    """The rows of ``root/lost.csv`` (none where there is none); a damaged one is refused."""
    path = Path(root) / LOST_FILE
    rows = read_rows(path, LOST_COLUMNS)
    for i, row in enumerate(rows, start=2):
        if not re.fullmatch(r"\d*", row["episodes_lost"]):
            raise SafexError(f"{path}: line {i} lacks a whole number of episodes lost.")
    return rows


def _segment_rows(run: Run, rel: str) -> list[list[str]]:
    segs = run.provenance or []
    out = []
    for i, seg in enumerate(segs):
        to = seg.get("to_episode")
        if to is None and i + 1 < len(segs):
            to = segs[i + 1].get("from_episode")
        if to is None and i + 1 == len(segs):
            to = len(run.log)  # a finished run's last segment ran to its last episode
        out.append([
            rel, str(seg.get("started") or UNKNOWN), str(seg.get("stopped") or UNKNOWN),
            f"{seg.get('from_episode', '?')}-{to}", str(seg.get("commit") or "")[:7], _cpu(seg),
            str(seg.get("machine") or "")[:8] or UNKNOWN, "the run",
        ])  # fmt: skip
    return out


def sitting_lines(runs: list[Run], root: Path) -> list[str]:
    """The sitting log: a row for each start of each run (from its provenance) and for each
    round its driver recorded, in order of time; then each run started again from nothing
    because its checkpoint was lost, with the core-hours that cost."""
    rounds = read_rounds(root)
    rows = []
    for run in runs:
        rows += _segment_rows(run, _rel(run, root))
    for r in rounds:
        rows.append([
            r["run"], r["started"], r["stopped"], f"{r['episodes_before']}-{r['episodes_after']}",
            r["commit"][:7], f"{r['cpu']} [{r['cpu_id']}]", r["machine"][:8] or UNKNOWN,
            "the driver",
        ])  # fmt: skip
    rows.sort(key=lambda row: (row[1], row[0]))
    lines = [
        "# Sittings: which machine ran what, and when",
        "",
        "Generated by `safex report` from each run's `provenance.json` (a segment for each start; "
        "runs made before safex recorded stops and machines show one segment, its stop and "
        f"machine {UNKNOWN}) and the driver's `{ROUNDS_FILE}` (the rounds of runs whose pinned "
        "code records neither: the episodes in the log before and after the round; a resumed "
        "run replays from its last checkpoint). Times are UTC; a machine is its boot's "
        "identifier, cut to 8 characters.",
        "",
        "| run | started | stopped | episodes | commit | CPU | machine | recorded by |",
        "|---|---|---|---|---|---|---|---|",
        *["| " + " | ".join(row) + " |" for row in rows],
        "",
    ]
    lost = read_lost(root)
    if lost:
        by_path = {_rel(r, root): r for r in runs}
        lines += ["## Runs started again from nothing (their checkpoint was lost)", ""]
        total = 0.0
        for row in lost:
            run = by_path.get(row["run"])
            if not row["episodes_lost"]:
                lines.append(f"- {row['run']}: lost ({row['noted']}), its episodes not counted")
                continue
            n = int(row["episodes_lost"])
            if run is None or "wall_s" not in run.log or len(run.log) < n:
                cost = "its cost is computed once the run is published"
            else:
                hours = float(run.log["wall_s"].iloc[n - 1]) / 3600 if n else 0.0
                total += hours
                cost = f"{hours:.2f} core-hours (its own clock to episode {n})"
            lines.append(f"- {row['run']}: {n} episodes lost ({row['noted']}), {cost}")
        lines += ["", f"In all {len(lost)} runs started again, {total:.2f} core-hours by the "
                  "published runs' own clocks.", ""]  # fmt: skip
    return lines
