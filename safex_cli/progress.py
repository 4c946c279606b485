"""One progress display for every long job (recording, pretraining, training, grids).

On a terminal it is a rich progress bar. Without one (``nohup``, CI, ``make demo > log``, a Ray
worker) an animated bar would be cut to 80 columns and redrawn into the log, so the same calls
print plain, complete lines instead, one per reporting interval::

    sac hopper seed 0  ep 120/200  explore  len 78  return 170.3  205 steps/s  1:32 elapsed  ...

Jobs use ``add_task(description, total=n, stats="", unit="ep")`` and
``update(task, completed=k | advance=k, stats=...)``, whichever display they got.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

LineSink = Callable[[str], None]  # where plain progress lines go (stderr, or a grid's driver)

EVERY_ITEMS = 10  # a plain line at most every 10 episodes (epochs, ...) ...
EVERY_SECONDS = 30.0  # ... and at most every 30 s: whichever comes later


def progress_bar(enabled: bool | LineSink = True) -> Progress | PlainProgress:
    """The progress display of a long job, on stderr.

    ``enabled``: False for none; True for a rich bar on a terminal, plain lines otherwise; a
    callable to send the plain lines there (a grid's worker sends them to its driver).
    """
    if callable(enabled):
        return PlainProgress(enabled)
    if enabled and not sys.stderr.isatty():
        return PlainProgress(_to_stderr)
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[stats]}"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=Console(stderr=True),
        disable=not enabled,
    )


def _to_stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def say(text: str, console: Console | None = None) -> None:
    """A line the user should see now, as it is: on stderr (or through ``console``, a live rich
    bar's, which would otherwise draw over it), never wrapped."""
    console = console or Console(stderr=True)
    console.print(text, highlight=False, markup=False, soft_wrap=True)


def note(text: str, console: Console | None = None) -> None:
    """One sentence the user should see now (not an error), as :func:`say` prints it."""
    say(f"note: {text}", console)


def clock(seconds: float) -> str:
    """1:32, or 1:02:03 past an hour."""
    s = max(0, round(seconds))
    h, m = divmod(s // 60, 60)
    return f"{h}:{m:02d}:{s % 60:02d}" if h else f"{m}:{s % 60:02d}"


@dataclass
class _Job:
    description: str
    total: int | None
    completed: int
    stats: str
    unit: str
    every: int
    seconds: float
    started: float
    start_completed: int
    printed: int  # `completed` at the last line
    printed_at: float


class PlainProgress:
    """rich's ``Progress`` calls, printed as one complete line per job every ``every`` items
    and ``seconds`` seconds, whichever comes later (a job's own ``every=``/``seconds=`` given
    to :meth:`add_task` win), plus a last line when a job completes or the display closes."""

    def __init__(self, sink: LineSink, clock: Callable[[], float] = time.monotonic):
        self.sink, self.clock = sink, clock
        self.jobs: list[_Job] = []
        self.every, self.seconds = EVERY_ITEMS, _seconds()

    def __enter__(self) -> PlainProgress:
        return self

    def __exit__(self, *exc) -> None:
        for job in self.jobs:
            if job.completed != job.printed:
                self._print(job)

    def add_task(
        self,
        description: str,
        total: float | None = None,
        completed: int = 0,
        stats: str = "",
        unit: str = "",
        every: int | None = None,
        seconds: float | None = None,
        **_: Any,
    ) -> int:
        now = self.clock()
        self.jobs.append(
            _Job(
                description, None if total is None else int(total), int(completed), stats, unit,
                self.every if every is None else every,
                self.seconds if seconds is None else seconds,
                now, int(completed), int(completed), now,
            )
        )  # fmt: skip
        return len(self.jobs) - 1

    def update(
        self,
        task: int,
        completed: float | None = None,
        advance: float | None = None,
        stats: str | None = None,
        total: float | None = None,
        **_: Any,
    ) -> None:
        job = self.jobs[task]
        if total is not None:
            job.total = int(total)
        if completed is not None:
            job.completed = int(completed)
        if advance is not None:
            job.completed += int(advance)
        if stats is not None:
            job.stats = stats
        now = self.clock()
        due = job.completed - job.printed >= job.every and now - job.printed_at >= job.seconds
        if due or (job.completed == job.total and job.completed != job.printed):
            self._print(job)

    def line(self, job: _Job) -> str:
        now = self.clock()
        done = f"{job.unit} " if job.unit else ""
        done += f"{job.completed}/{job.total}" if job.total is not None else f"{job.completed}"
        parts = [job.description, done, job.stats, f"{clock(now - job.started)} elapsed"]
        rate = (job.completed - job.start_completed) / max(now - job.started, 1e-9)
        if job.total is not None and job.completed < job.total and rate > 0:
            parts.append(f"{clock((job.total - job.completed) / rate)} left")
        return "  ".join(p for p in parts if p)

    def _print(self, job: _Job) -> None:
        self.sink(self.line(job))
        job.printed, job.printed_at = job.completed, self.clock()


def _seconds() -> float:
    """The plain lines' interval: ``SAFEX_PROGRESS_SECONDS`` where set (a test, a quick look at
    a log), else 30 s."""
    try:
        return float(os.environ.get("SAFEX_PROGRESS_SECONDS", EVERY_SECONDS))
    except ValueError:
        return EVERY_SECONDS
