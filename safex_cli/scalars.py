"""Training diagnostics: per-step scalars summed on the device, written every ``log_every`` steps.

Each learner returns or keeps its per-step values as tensors, added into a :class:`StepStats`
(one kernel, no host synchronisation); every ``log_every`` environment steps the run reads the
means since the last write (one synchronisation) and :class:`ScalarLog` writes them as one row of
``scalars.csv`` and as TensorBoard scalars under ``tb/`` in the run directory, tags in the style
of Stable-Baselines3 and CleanRL (``losses/critic``, ``charts/SPS``). A resumed run trims the
rows and the TensorBoard events after its checkpoint, so the scalars continue with no gap and no
repeat.
"""

from __future__ import annotations

import contextlib
import csv
import math
import os
import time
from pathlib import Path

import numpy as np
import torch

from safex_cli.files import RowLog, replacing, write_rows
from safex_cli.tags import RENAMED_TAGS

# the SAC update's per-step values, in the order ``SAC.update`` returns them
SAC_TAGS = (
    "losses/critic",  # sum over the twin critics of the mean squared Bellman error
    "losses/actor",  # mean of alpha * log pi - min_k Q_k
    "losses/alpha",  # the entropy coefficient
    "losses/alpha_loss",
    "losses/entropy",  # -mean log pi of the batch's fresh actions
    "losses/q_mean",  # mean Q of the batch's actions, over both critics
    "reward/mean",  # mean reward the agent learns from (intrinsic and/or shaped)
)
SAFETY_TAGS = (
    "safety/loss",  # the safety model's L2 loss on the batches it learns from
    "safety/mean_prediction",  # its mean prediction on those batches
    "safety/rank_corr",  # on the episodes finished in the window: OwnStates
    "safety/pred_min",
    "safety/pred_max",
)


class StepStats:
    """Named sums of per-step values on the device; :meth:`take` gives their means and starts
    over."""

    def __init__(self, names: tuple[str, ...], device: torch.device | str = "cpu"):
        self.names = tuple(names)
        self.sums = torch.zeros(len(self.names), device=device)
        self._slots = list(self.sums.unbind())  # views: one foreach add updates them all
        self.count = 0

    def add(self, values: dict[str, torch.Tensor]) -> None:
        """Add one step's values (0-d tensors, one per name): a single kernel launch."""
        torch._foreach_add_(self._slots, [values[name] for name in self.names])
        self.count += 1

    def take(self) -> dict[str, float] | None:
        if self.count == 0:
            return None
        means = (self.sums / self.count).tolist()  # the one host synchronisation
        self.sums.zero_()
        self.count = 0
        return dict(zip(self.names, means, strict=True))

    def state_dict(self) -> dict:
        return {"sums": self.sums.clone(), "count": self.count}

    def load_state_dict(self, state: dict) -> None:
        self.sums.copy_(state["sums"])
        self.count = int(state["count"])


def explore_tags(module: object | None) -> tuple[str, ...]:
    """The exploration module's tags: the intrinsic reward's mean and standard deviation over
    the batches it scored, then each of its own metrics (``RewardModule.metrics``); none
    without a module."""
    if module is None:
        return ()
    names = tuple(getattr(module, "metrics", ()))
    return ("explore/intrinsic_mean", "explore/intrinsic_std", *(f"explore/{n}" for n in names))


EXPLORE_SUMS = ("reward_sum", "reward_sq_sum")  # per step, before the module's own metrics


def explore_row(m: dict[str, float], batch: int) -> list[float]:
    """The module's per-step sums (``EXPLORE_SUMS``, then its metrics), averaged over the steps
    -> the values of :func:`explore_tags`: the intrinsic mean and std over the window, then the
    metrics."""
    mean, square = m["reward_sum"] / batch, m["reward_sq_sum"] / batch
    rest = [v for k, v in m.items() if k not in EXPLORE_SUMS]
    return [mean, math.sqrt(max(square - mean * mean, 0.0)), *rest]


def safety_row(sums: list[float], calls: int, batch: int, learns: bool) -> list[float | str]:
    """Sums of (loss, summed prediction) over ``calls`` -> the mean loss ("" for a frozen
    model; a batch with no labelled state counts 0) and the mean prediction."""
    loss, pred = sums
    return [loss / calls if learns else "", pred / (calls * batch)]


class OwnStates:
    """The safety model on the agent's own episodes, gathered at each episode's end (off the
    per-step path): the mean over the window's episodes of the within-episode rank correlation
    between prediction and ``-i`` (``safety.model.rank_corr``), and the smallest and largest
    prediction on their states. Episodes of one state or constant predictions have no rank
    correlation and count only in the extremes."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.rank_sum, self.ranked = 0.0, 0
        self.low, self.high = math.inf, -math.inf

    def add(self, pred: np.ndarray) -> None:
        from safex_cli.safety.model import rank_corr

        r = rank_corr(pred)
        if not math.isnan(r):
            self.rank_sum, self.ranked = self.rank_sum + r, self.ranked + 1
        self.low, self.high = min(self.low, float(pred.min())), max(self.high, float(pred.max()))

    def take(self) -> list[float | str]:
        """(rank correlation, smallest, largest) of the window, "" where it had none; starts
        over."""
        row: list[float | str] = [
            self.rank_sum / self.ranked if self.ranked else "",
            self.low if self.low <= self.high else "",
            self.high if self.low <= self.high else "",
        ]
        self.reset()
        return row

    def state_dict(self) -> dict:
        return dict(vars(self))

    def load_state_dict(self, state: dict) -> None:
        vars(self).update(state)


class ScalarLog:
    """``scalars.csv`` (whole rows only, as ``episodes.csv``) and TensorBoard events in ``tb/``."""

    def __init__(self, run: Path, tags: list[str], resume_step: int | None = None):
        self.path = run / "scalars.csv"
        self.tags = tags
        if resume_step is not None:
            trim_scalars(self.path, resume_step, ["step", *tags])
            trim_events(run / "tb", resume_step)
        self.rows = RowLog(self.path, ["step", *tags])
        from torch.utils.tensorboard import SummaryWriter

        self.writer = SummaryWriter(str(run / "tb"), flush_secs=30)

    def write(self, step: int, values: dict[str, float | str]) -> None:
        self.rows.append([step, *(_cell(values.get(t, "")) for t in self.tags)])
        for tag, value in values.items():
            if value != "":
                self.writer.add_scalar(tag, value, step)

    def episode(self, step: int, length: int, ret: float) -> None:
        self.writer.add_scalar("charts/episodic_return", ret, step)
        self.writer.add_scalar("charts/episodic_length", length, step)

    def flush(self) -> None:
        """Before a checkpoint: the events it covers are on disk, whatever happens next."""
        self.writer.flush()

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.writer.close()
        self.rows.close()


def _cell(value: float | str) -> str:
    return value if isinstance(value, str) else repr(round(value, 8))


def trim_scalars(path: Path, step: int, header: list[str]) -> None:
    """Keep the rows up to ``step`` (those the checkpoint knows about), under ``header``
    (``files.write_rows``: a resumed log an older safex began gets this one's columns)."""
    if not path.exists():
        return
    lines = path.read_bytes().decode().splitlines(keepends=True)  # its own line ends: csv's \r\n
    if lines:  # a column an older safex named otherwise keeps its values under the new name
        names = [RENAMED_TAGS.get(n, n) for n in next(csv.reader(lines[:1]))]
        ending = lines[0][len(lines[0].rstrip("\r\n")) :]
        lines[0] = ",".join(names) + ending
    write_rows(
        path, header, lines[:1] + [ln for ln in lines[1:] if int(ln.split(",", 1)[0]) <= step]
    )


def trim_events(folder: Path, step: int) -> None:
    """Before a resumed run writes its events: drop the TensorBoard events after ``step`` (those
    a killed run wrote after its checkpoint) from the event files in ``folder``, each rewritten
    whole, and move the files' timestamps back, keeping their order, until the newest is older
    than now, so that the resumed run's new file sorts (and is read) after them. TensorBoard's
    own ``purge_step`` needs that order too, which a new file made in the same second as the
    killed one, by a process of a lower pid (or on a node whose clock is behind), lacks."""
    from tensorboard.backend.event_processing.event_file_loader import RawEventFileLoader
    from tensorboard.compat.proto.event_pb2 import Event
    from tensorboard.summary.writer.record_writer import RecordWriter

    files = []
    for path in sorted(Path(folder).glob("events.out.tfevents.*")):
        records = list(RawEventFileLoader(str(path)).Load())
        kept = [r for r in records if Event.FromString(r).step <= step]
        if len(kept) < len(records):
            with replacing(path) as w, open(w.tmp, "wb") as f:
                writer = RecordWriter(f)
                for record in kept:
                    writer.write(record)
        parts = path.name.split(".")  # events.out.tfevents.<time>.<host>.<pid>.<n>
        if len(parts) > 3 and parts[3].isdigit():
            files.append((path, parts))
    if not files:
        return
    shift = max(1, max(int(parts[3]) for _, parts in files) - int(time.time()) + 1)
    for path, parts in files:
        parts[3] = str(int(parts[3]) - shift)
        os.replace(path, path.with_name(".".join(parts)))
