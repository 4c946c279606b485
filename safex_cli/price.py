"""What a run or a grid costs on this machine, said on the first line, before any work.

The steps are the estimate ``safex grid --dry-run`` prints (``cost.py``): episodes times the
paper's Table 1 lengths for its tasks and methods, half the step cap for others. The speed
cannot be measured without delaying the start, so it is remembered: every ``--dry-run``
calibration and every run's own first 1,000 learning steps (``SpeedCallback``) write the
steps per second they measured into a small cache (``$SAFEX_CACHE``, by default
``~/.cache/safex/speeds.json``), keyed by the CPU (model and identity) and the kind of run
(task, algorithm, safety, threads, compile, implementation, batch, network). A run with no
speed remembered for its CPU and kind says so and prints its time once its first learning
steps are timed. The cache is only a cache: a file that cannot be read is treated as empty and
written anew, and one that cannot be written is left as it is.
"""

from __future__ import annotations

import json
import os
from datetime import date
from pathlib import Path
from typing import TYPE_CHECKING

from safex_cli.algorithms import label

if TYPE_CHECKING:
    from safex_cli.config import RunConfig

CACHE_ENV = "SAFEX_CACHE"
TIMED_STEPS = 1000  # a run's learning steps timed for its price ...
PAPER_EPISODES = 2500  # the episodes of a phase after which the paper measured its lengths
SKIPPED_STEPS = 100  # ... after these, which hold a compiled update's first calls


def expected_length(task: str, algo: str, safety: bool) -> tuple[float, float]:
    """Mean episode length of the exploration and the task phase, from the paper's Table 1; half
    the step cap for a task or a method the paper did not run (RND, say)."""
    from safex_cli.envs import resolve_task
    from safex_cli.report.paper import PAPER_TABLE1
    from safex_cli.tasks import episode_cap

    row = PAPER_TABLE1.get(task, {}).get(label(algo, safety))
    if row is None:
        half = episode_cap(resolve_task(task).env_id) / 2
        return half, half
    _, exp_length, task_length = row
    return float(exp_length), float(task_length)


def run_steps(cfg: RunConfig, exp_length: float | None = None) -> int:
    """Environment steps of a whole run of ``cfg``: its episodes at ``exp_length`` (default:
    the paper's, as :func:`expected_length`) and the task phase's length, within its budget."""
    paper_exp, task_length = expected_length(cfg.task, cfg.algo, cfg.safety)
    exp = paper_exp if exp_length is None else exp_length
    steps = round(cfg.episodes_per_phase * (exp + (task_length if cfg.phases == "both" else 0)))
    return steps if cfg.max_env_steps is None else min(steps, cfg.max_env_steps)


def cache_file() -> Path:
    root = os.environ.get(CACHE_ENV) or str(Path.home() / ".cache" / "safex")
    return Path(root) / "speeds.json"


def speed_key(cfg: RunConfig) -> str:
    """The cache's key of a kind of run of ``cfg`` on this CPU."""
    from safex_cli.machine import cpu_id_text, cpu_identity, cpu_model

    return (
        f"{cpu_model()}; {cpu_id_text(cpu_identity())}; {cfg.task} "
        f"{label(cfg.algo, cfg.safety)}; {cfg.threads} threads; "
        f"{'compiled' if cfg.compile else 'eager'}; impl {cfg.impl}; batch {cfg.batch_size}; "
        f"hidden {cfg.sac.hidden}"
    )


def calibration_key(cfg: RunConfig) -> str:
    """The key of what ``cost.calibrate`` times for ``cfg``: one thread, eager, the backend."""
    import dataclasses

    return speed_key(dataclasses.replace(cfg, threads=1, compile=False, impl="auto"))


def _read() -> dict:
    try:
        data = json.loads(cache_file().read_text())
    except (OSError, ValueError):  # none yet, or damaged: an empty cache
        return {}
    return data if isinstance(data, dict) else {}


def known_speed(key: str) -> tuple[float, str] | None:
    """(steps per second, the day it was measured) remembered for ``key``, or None."""
    entry = _read().get(key)
    try:
        sps, day = float(entry["steps_per_second"]), str(entry["measured"])
    except (TypeError, KeyError, ValueError):
        return None
    return (sps, day) if sps > 0 else None


def remember_speed(key: str, steps_per_second: float) -> None:
    """Remember ``steps_per_second`` for ``key`` (the last measurement wins)."""
    from safex_cli.files import atomic_write

    data = _read()
    data[key] = {"steps_per_second": steps_per_second, "measured": date.today().isoformat()}
    try:
        path = cache_file()
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(path, json.dumps(data, indent=1, sort_keys=True) + "\n")
    except OSError:  # a read-only or full disk: a price is not worth a failed run
        pass


def basis(cfg: RunConfig) -> str:
    """Where :func:`run_steps`' figure comes from, in words."""
    from safex_cli.report.paper import PAPER_TABLE1

    budget = cfg.max_env_steps
    if budget is not None and run_steps(cfg) == budget:
        return "its step budget"
    if label(cfg.algo, cfg.safety) in PAPER_TABLE1.get(cfg.task, {}):
        if cfg.episodes_per_phase < PAPER_EPISODES:
            return f"at the paper's episode lengths after {PAPER_EPISODES:,} episodes: an upper end"
        return "at the paper's episode lengths"
    return "at half the step cap, a task or method the paper did not run"


def hours(seconds: float) -> str:
    """A duration as a price gives it: '14.2 h', '25 min', 'under a minute'."""
    if seconds >= 3600:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds / 60:.0f} min" if seconds >= 60 else "under a minute"


def about(seconds: float) -> str:
    return hours(seconds) if seconds < 60 else f"about {hours(seconds)}"


def run_price(cfg: RunConfig, done_steps: int = 0) -> str:
    """The first line of ``safex train``: the run, its profile, its episodes, its steps and
    its time here (or that its time is printed once measured)."""
    phases = "2 phases" if cfg.phases == "both" else "the exploration phase"
    steps = run_steps(cfg)
    left = max(steps - done_steps, 0)
    what = (
        f"{label(cfg.algo, cfg.safety)} on {cfg.task}, seed {cfg.seed}, profile {cfg.profile}: "
        f"{phases} of {cfg.episodes_per_phase:,} episodes, about {steps:,} environment steps "
        f"({basis(cfg)}{f'; {left:,} to go' if done_steps else ''})"
    )
    found = known_speed(speed_key(cfg))
    if found is not None:
        sps, day = found
        return f"{what}, {about(left / sps)} here ({sps:.0f} steps/s measured on {day})"
    found = known_speed(calibration_key(cfg))
    if found is not None:
        sps, day = found
        return (
            f"{what}, {about(left / sps)} here at the one eager thread 'safex grid "
            f"--dry-run' measured on {day} ({sps:.0f} steps/s)"
        )
    return (
        f"{what}; its time is not yet measured on this CPU: it is printed after its first "
        f"{TIMED_STEPS:,} learning steps"
    )


def measured_line(cfg: RunConfig, steps_per_second: float, env_steps: int) -> str:
    """What a run says once its own first learning steps are timed."""
    steps = run_steps(cfg)
    left = steps - env_steps
    if left <= 0:
        return (
            f"{steps_per_second:.0f} steps/s here; the run is past its estimate of {steps:,} "
            "steps"
        )
    return (
        f"{steps_per_second:.0f} steps/s here: {about(left / steps_per_second)} for the "
        f"run's remaining {left:,} steps ({basis(cfg)})"
    )

