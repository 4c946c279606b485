"""One progress bar style for every long job (recording, pretraining, training)."""

from __future__ import annotations

import os
import sys

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)


def progress_bar(enabled: bool = True) -> Progress:
    """A rich progress bar on stderr: description, bar, done/total, stats, elapsed and ETA.

    Use ``progress.add_task(desc, total=n, stats="")`` and ``update(task, stats=...)``.
    It is silent when disabled or when stderr is not a terminal under CI.
    """
    quiet = not enabled or (os.environ.get("CI") and not sys.stderr.isatty())
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[stats]}"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=Console(stderr=True),
        disable=bool(quiet),
    )
