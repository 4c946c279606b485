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
from safex_cli.storage import DONE, EXPLORED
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


def read_provenance(run: Path) -> list[dict] | None:
    """The segments of a run's ``provenance.json`` (which code and CPU ran it, from which
    episode), or None for a run made before safex kept them, or a damaged file."""
    try:
        return list(json.loads((run / "provenance.json").read_text())["segments"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


REPORTED_COLUMNS = ("phase", "length", "return")  # of episodes.csv: what the tables need


def find_runs(root: Path) -> tuple[list[Run], list[str]]:
    """Every run directory under ``root``; and a note for each one that cannot be used."""
    runs, notes, explored_runs = [], [], []
    for cfg_path in sorted(Path(root).rglob("config.json")):
        run = cfg_path.parent
        try:
            cfg = json.loads(cfg_path.read_text())
            log = pd.read_csv(run / "episodes.csv")
        except (OSError, ValueError) as e:
            notes.append(f"{run}: unreadable ({type(e).__name__})")
            continue
        missing = [c for c in REPORTED_COLUMNS if c not in log.columns]
        if missing:
            notes.append(f"{run}: its episodes.csv has no column {', '.join(missing)}, left out")
            continue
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
            )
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
