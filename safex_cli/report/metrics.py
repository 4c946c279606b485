"""Metrics from episode logs (docs/design.md): reads ``config.json``, ``episodes.csv``, the
markers ``done`` and ``explored`` (a run that played its exploration phase only) and
``provenance.json`` (which code and CPU ran it).

Acc Reward = highest episode return in the task phase; Exp. Length = mean episode length in the
exploration phase; Task Length = mean episode length in the task phase. Each is computed per run,
then averaged over seeds with the standard deviation; the statistics of the change in Exp. Length
with the enhancement are in ``stats.py``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from safex_cli.algorithms import label
from safex_cli.config import RNG_SCHEME  # one stream per purpose: the arms of a seed share them
from safex_cli.envs import env_kwargs_text
from safex_cli.errors import SafexError
from safex_cli.storage import DONE, EXPLORED
from safex_cli.tags import read_scalars
from safex_cli.tasks import EPISODE_CAP, episode_cap

METRICS = ("acc_reward", "exp_length", "task_length")


@dataclass
class Run:
    path: Path
    task: str
    algo: str
    safety: bool
    seed: int
    episodes_per_phase: int
    log: pd.DataFrame
    crn: bool = False  # shares its seed's random numbers with its other arm (RNG_SCHEME)
    cap: int = EPISODE_CAP  # its task's step cap
    provenance: list[dict] | None = None  # provenance.json's segments; None: an older run's
    warmup_steps: int = 0  # config.json's, or its profile's where it lacks the field
    scalars: pd.DataFrame | None = None  # scalars.csv, checked (None: the run logged none)
    shaping: str | None = None  # a +safety run's shaping.form (safety/shaping.py); None: plain


def run_cost(run: Run) -> tuple[float, float] | None:
    """(environment steps, seconds by its own clock) of a run, from its log's last row; None
    where the log keeps no clock."""
    log = run.log
    if not {"env_steps", "wall_s"} <= set(log.columns) or log.empty or log.wall_s.iloc[-1] <= 0:
        return None
    return float(log.env_steps.iloc[-1]), float(log.wall_s.iloc[-1])


# A run folder, read one way by every command that reads runs (report, compare, grid, cost):
# each file checked, a damaged one refused in one sentence naming it, never averaged over; a
# field an older published format lacks is read with the documented default below, said once.
REQUIRED = {"task": str, "algo": str, "safety": bool, "seed": int, "episodes_per_phase": int}
DEFAULTS = {  # config.json's fields added after runs were published, and what an older run means
    "warmup_steps": "its profile's warm-up (every run before the field used its profile's)",
    "env_id": "its task's environment",
    "phases": "both phases",
    "shaping.form": "the paper's form, r * (1 + alpha * safety(s)) (every run before the setting "
    "used it)",
}  # a config without "rng" drew every number from one generator: its arms share none (crn)
REPORTED_COLUMNS = ("phase", "length", "return")  # of episodes.csv: what the tables need
NUMERIC_COLUMNS = ("length", "return", "env_steps", "wall_s")  # finite wherever present


def read_provenance(run: Path) -> list[dict] | None:
    """The segments of a run's ``provenance.json`` (which code and CPU ran it, from which
    episode), or None for a run made before safex kept them; a damaged one is refused."""
    path = run / "provenance.json"
    if not path.exists():
        return None
    try:
        segments = json.loads(path.read_text())["segments"]
        if not isinstance(segments, list) or not all(isinstance(x, dict) for x in segments):
            raise TypeError
        return list(segments)
    except (OSError, ValueError, KeyError, TypeError):
        raise SafexError(
            f"{path} is damaged: it is not a JSON object with a list of segments."
        ) from None


def read_config(run: Path) -> tuple[dict, list[str]]:
    """A run's ``config.json``, checked, with the documented defaults filled in for the fields
    an older format lacks; and the names of those it filled."""
    from safex_cli.config import PROFILES
    from safex_cli.tasks import TASKS

    path = run / "config.json"
    try:
        cfg = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise SafexError(f"{path} is damaged: not JSON ({type(e).__name__}).") from None
    if not isinstance(cfg, dict):
        raise SafexError(f"{path} is damaged: not a JSON object.")
    for key, kind in REQUIRED.items():
        value = cfg.get(key)
        ok = isinstance(value, kind) and not (kind is int and isinstance(value, bool))
        if not ok or (kind is int and value < (1 if key == "episodes_per_phase" else 0)):
            what = "missing" if key not in cfg else f"{value!r}, not a {kind.__name__}"
            raise SafexError(f"{path} is damaged: its {key} is {what}.")
    filled = []
    if "warmup_steps" not in cfg:
        profile = PROFILES.get(str(cfg.get("profile")))
        if profile is None or "warmup_steps" not in profile.settings:
            raise SafexError(
                f"{path} has no warmup_steps and no known profile to read it from."
            )
        cfg["warmup_steps"] = profile.settings["warmup_steps"]
        filled.append("warmup_steps")
    elif not isinstance(cfg["warmup_steps"], int) or cfg["warmup_steps"] < 0:
        raise SafexError(f"{path} is damaged: its warmup_steps is {cfg['warmup_steps']!r}.")
    if "env_id" not in cfg and cfg["task"] in TASKS:
        cfg["env_id"] = TASKS[cfg["task"]].env_id
        filled.append("env_id")
    if "phases" not in cfg:
        cfg["phases"] = "both"
        filled.append("phases")
    if cfg["safety"]:  # how its reward was shaped
        from safex_cli.config import SHAPING_FORMS

        shaping = cfg.get("shaping", {})
        if not isinstance(shaping, dict):
            raise SafexError(f"{path} is damaged: its shaping is {shaping!r}, not a table.")
        if "form" not in shaping:
            cfg["shaping"] = {**shaping, "form": "paper"}
            filled.append("shaping.form")
        elif shaping["form"] not in SHAPING_FORMS:
            raise SafexError(
                f"{path} is damaged: its shaping.form is {shaping['form']!r}, not one of "
                f"{', '.join(SHAPING_FORMS)}."
            )
    return cfg, filled


def read_log(run: Path) -> pd.DataFrame:
    """A run's ``episodes.csv``, checked: a table with the reported columns, a known phase in
    every row, and finite numbers (a NaN or infinite length or return is damage, never a value
    to average over)."""
    path = run / "episodes.csv"
    if not path.is_file():
        raise SafexError(f"{path} is missing.")
    if path.stat().st_size == 0:
        raise SafexError(f"{path} is empty (0 bytes): not an episode log.")
    try:
        log = pd.read_csv(path)
    except (OSError, ValueError) as e:
        raise SafexError(f"{path} is damaged: not a CSV table ({type(e).__name__}).") from None
    missing = [c for c in REPORTED_COLUMNS if c not in log.columns]
    if missing:
        raise SafexError(f"{path} is damaged: it has no column {', '.join(missing)}.")
    phases = set(log.phase.dropna().unique()) - {"explore", "task"}
    if phases or log.phase.isna().any():
        raise SafexError(f"{path} is damaged: a row's phase is not explore or task.")
    for column in (c for c in NUMERIC_COLUMNS if c in log.columns):
        values = pd.to_numeric(log[column], errors="coerce")
        bad = ~np.isfinite(values.to_numpy(dtype=float))
        if bad.any():
            row = int(np.flatnonzero(bad)[0])
            raise SafexError(
                f"{path} is damaged: its {column} in row {row + 1} is "
                f"{log[column].iloc[row]!r}, not a finite number."
            )
        log[column] = values
    return log


def find_runs(root: Path) -> tuple[list[Run], list[str]]:
    """Every finished run under ``root``, each read and checked (a damaged file is refused in
    one sentence); and a note for each run left out (unfinished) and each default read."""
    runs, notes, explored_runs = [], [], []
    defaults: dict[str, int] = {}
    for cfg_path in sorted(Path(root).rglob("config.json")):
        run = cfg_path.parent
        cfg, filled = read_config(run)
        log = read_log(run)
        scalars = read_scalars(run / "scalars.csv") if (run / "scalars.csv").exists() else None
        for name in filled:
            defaults[name] = defaults.get(name, 0) + 1
        explored = (run / EXPLORED).exists() and not (run / DONE).exists()
        if explored:  # phases = explore: its Exp. Length only
            explored_runs.append(run)
        elif not (run / DONE).exists():
            phases = 1 if cfg.get("phases") == "explore" else 2  # the episodes it will play
            notes.append(
                f"{run}: unfinished ({len(log)} of {phases * cfg['episodes_per_phase']} "
                "episodes), left out"
            )
            continue
        if not (log.phase == "explore").any():
            raise SafexError(f"{run / 'episodes.csv'} has no episodes, yet the run is marked "
                             "finished.")  # fmt: skip
        task = cfg["task"]
        if cfg.get("env_kwargs"):  # another environment: its own task in every table
            task += f"[{env_kwargs_text(cfg['env_kwargs'])}]"
        runs.append(
            Run(
                run,
                task,
                cfg["algo"],
                bool(cfg["safety"]),
                int(cfg["seed"]),
                int(cfg["episodes_per_phase"]),
                log,
                cfg.get("rng") == RNG_SCHEME,
                episode_cap(cfg["env_id"]) if cfg.get("env_id") else EPISODE_CAP,
                read_provenance(run),
                int(cfg["warmup_steps"]),
                scalars,
                cfg["shaping"]["form"] if cfg["safety"] else None,
            )
        )
    for name, n in defaults.items():
        notes.append(
            f"{n} run{'s' if n > 1 else ''} lack {name} in config.json (an older format): read "
            f"as {DEFAULTS[name]}"
        )
    if explored_runs:
        notes.append(
            f"{len(explored_runs)} runs played their exploration phase only (phases = explore): "
            "their Exp. Length is reported, their Acc Reward and Task Length are left empty "
            "(no task phase was played)"
        )
    return runs, notes


def run_metrics(log: pd.DataFrame) -> dict[str, float]:
    explore, task = log[log.phase == "explore"], log[log.phase == "task"]
    return {
        "acc_reward": float(task["return"].max()) if len(task) else float("nan"),
        "exp_length": float(explore["length"].mean()) if len(explore) else float("nan"),
        "task_length": float(task["length"].mean()) if len(task) else float("nan"),
    }


def per_run_table(runs: list[Run]) -> pd.DataFrame:
    return pd.DataFrame(
        [
            {
                "task": r.task,
                "algo": r.algo,
                "safety": r.safety,
                "seed": r.seed,
                "crn": r.crn,
                "cap": r.cap,
                **run_metrics(r.log),
            }
            for r in runs
        ]
    )


def summary_table(per_run: pd.DataFrame) -> pd.DataFrame:
    """Mean, standard deviation (ddof=1; NaN for one seed, which has no spread, so table1.csv
    leaves it empty rather than claiming 0) and seed count per task and row."""
    rows = []
    for (task, algo, safety), g in per_run.groupby(["task", "algo", "safety"]):
        row = {
            "task": task,
            "row": label(algo, safety),
            "algo": algo,
            "safety": safety,
            "seeds": len(g),
        }
        for m in METRICS:
            row[f"{m}_mean"] = float(g[m].mean())
            row[f"{m}_std"] = float(g[m].std(ddof=1)) if len(g) > 1 else math.nan
        rows.append(row)
    return pd.DataFrame(rows)


def bootstrap_mean_ci(
    samples: np.ndarray, n_boot: int = 2000, seed: int = 0, axis: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """95% percentile bootstrap interval of the mean over ``axis`` (the seeds)."""
    samples = np.asarray(samples, dtype=float)
    n = samples.shape[axis]
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, n, size=(n_boot, n))
    means = np.take(samples, idx, axis=axis).mean(axis=axis + 1)
    return np.percentile(means, 2.5, axis=0), np.percentile(means, 97.5, axis=0)
