"""What a run tells its observers, as Stable-Baselines3's callbacks: the training scalars
(``scalars.csv``, TensorBoard, W&B), the progress bar, and the copy to storage."""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from safex_cli.price import SKIPPED_STEPS, TIMED_STEPS, measured_line, remember_speed, speed_key
from safex_cli.scalars import SAC_TAGS, SAFETY_TAGS, ScalarLog

if TYPE_CHECKING:
    from safex_cli.tracking import WandbMirror
    from safex_cli.train import Run


class Callback:
    """What a run tells its observers (as Stable-Baselines3's callbacks): each step, each
    finished episode (with its log row) and each checkpoint, before it is written."""

    def on_step(self, run: Run) -> None: ...

    def on_episode(self, run: Run, row: dict[str, Any]) -> None: ...

    def on_checkpoint(self, run: Run) -> None: ...

    def after_checkpoint(self, run: Run) -> None: ...

    def close(self) -> None: ...


class SyncCallback(Callback):
    """After each checkpoint, the run directory goes to storage (``storage.py``)."""

    def __init__(self, sync: Callable[[], None]):
        self.sync = sync

    def after_checkpoint(self, run: Run) -> None:
        self.sync()


class ScalarsCallback(Callback):
    """The training scalars (``scalars.py``) every ``log_every`` steps, and each episode's
    return and length in TensorBoard; flushed before each checkpoint, so that the checkpoint
    never covers events that are not on disk."""

    def __init__(self, run: Run, mirror: WandbMirror | None = None):
        self.mirror = mirror  # Weights & Biases, when asked for (tracking.py)
        tags = list(SAC_TAGS)
        tags += list(run.rewards.explore_tags)
        tags += list(SAFETY_TAGS) if run.rewards.safety is not None else []
        resumed = run.env_steps if run.env_steps > 0 else None
        self.log = ScalarLog(run.out, [*tags, "charts/SPS"], resumed)
        self.window = (time.perf_counter(), run.env_steps)  # for steps/s

    def on_step(self, run: Run) -> None:
        if run.env_steps % run.cfg.log_every:
            return
        updates = run.sac_stats.count
        values: dict[str, float | str] = {}
        sac = run.sac_stats.take()
        if sac is not None:
            values.update(run.agent.tags(sac, run.cfg.batch_size))
        values.update(run.rewards.scalars(updates))
        now = time.perf_counter()
        values["charts/SPS"] = (run.env_steps - self.window[1]) / max(now - self.window[0], 1e-9)
        self.window = (now, run.env_steps)
        self.log.write(run.env_steps, values)
        if self.mirror is not None:
            self.mirror.scalars(run.env_steps, values)

    def on_episode(self, run: Run, row: dict[str, Any]) -> None:
        self.log.episode(run.env_steps, row["length"], float(row["return"]))
        if self.mirror is not None:
            self.mirror.episode(run.env_steps, row)

    def on_checkpoint(self, run: Run) -> None:
        self.log.flush()

    def close(self) -> None:
        self.log.close()


class SpeedCallback(Callback):
    """Times the run's first ``price.TIMED_STEPS`` learning steps of this start (after the
    warm-up, and after ``price.SKIPPED_STEPS`` more that hold a compiled update's first calls),
    remembers the speed for the next run's price line (``price.py``) and, with ``say``, says the
    run's time left."""

    def __init__(self, run: Run, say: Callable[[str], None] | None = None):
        self.say = say
        self.begin = max(run.cfg.warmup_steps, run.env_steps) + SKIPPED_STEPS
        self.end = self.begin + TIMED_STEPS
        self.t0: float | None = None

    def on_step(self, run: Run) -> None:
        if run.env_steps == self.begin:
            self.t0 = time.perf_counter()
        elif run.env_steps == self.end and self.t0 is not None:
            sps = (self.end - self.begin) / max(time.perf_counter() - self.t0, 1e-9)
            remember_speed(speed_key(run.cfg), sps)
            if self.say is not None:
                self.say(measured_line(run.cfg, sps, run.env_steps))


class SignCallback(Callback):
    """Says, once, when a +safety run's first ``EPISODES`` episodes paid negative returns on
    average under the paper's transform, which then lowers the reward of safe states."""

    EPISODES = 10

    def __init__(self, run: Run, say: Callable[[str], None] | None = None):
        shaped = run.cfg.safety and run.cfg.shaping.form == "paper"
        self.say = say if shaped and run.episode == 0 else None  # a new run: all ten seen
        self.returns: list[float] = []

    def on_episode(self, run: Run, row: dict[str, Any]) -> None:
        if self.say is None:
            return
        self.returns.append(float(row["return"]))
        if row["episode"] == self.EPISODES - 1:
            if np.mean(self.returns) < 0:
                self.say(
                    f"the run's first {self.EPISODES} episodes returned "
                    f"{np.mean(self.returns):.1f} on average: with negative rewards the paper's "
                    "transform r * (1 + alpha * safety) lowers the reward of the states the "
                    "model calls safe (--set shaping.form=sign_aware raises it instead)."
                )
            self.say = None


class ProgressCallback(Callback):
    """The progress bar: episodes done (steps, for a run with a step budget, such as a
    demonstrator's, which ends on its steps), and the last 10 episodes' length, return and
    speed."""

    def __init__(self, run: Run, bar):
        self.bar = bar
        self.by_steps = run.cfg.max_env_steps is not None
        self.job = bar.add_task(
            f"{run.cfg.algo} {run.cfg.task} seed {run.cfg.seed}",
            total=run.cfg.max_env_steps if self.by_steps else run.total_episodes,
            completed=run.env_steps if self.by_steps else run.episode,
            stats="",
            unit="steps" if self.by_steps else "ep",
            every=1000 if self.by_steps else None,  # plain lines: as often as every 10 episodes
        )
        self.recent: deque[tuple[int, float]] = deque(maxlen=10)
        self.since, self.steps = time.perf_counter(), 0

    def on_episode(self, run: Run, row: dict[str, Any]) -> None:
        length, ret = row["length"], float(row["return"])
        self.recent.append((length, ret))
        self.steps += length
        now = time.perf_counter()
        self.bar.update(
            self.job,
            completed=run.env_steps if self.by_steps else run.episode,
            stats=(  # the row's phase: after its last episode the run has switched already
                f"{row['phase']}  len {np.mean([r[0] for r in self.recent]):.0f}  "
                f"return {np.mean([r[1] for r in self.recent]):.1f}  "
                f"{self.steps / max(now - self.since, 1e-9):.0f} steps/s"
            ),
        )
        if now - self.since > 10:
            self.since, self.steps = now, 0
