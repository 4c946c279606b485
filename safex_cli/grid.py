"""Many runs: tasks x algorithms x {plain, +safety} x seeds, on a local process pool or on Ray.

Per task, the demonstrations are recorded (with a freshly trained SAC demonstrator) or reused,
and the safety model is pretrained once and shared by that task's safety runs. A run that has
``done`` is skipped, an interrupted one is resumed, and a failing one is reported while the
others go on. Each run writes its own run directory, so the report reads the same files whether
the runs were made here or on a Ray worker elsewhere.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import tempfile
import threading
import traceback
from collections.abc import Callable
from concurrent.futures import CancelledError, ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import tomllib

from safex_cli.algorithms import REGISTRY
from safex_cli.config import PAPER_ALGOS, PROFILES, flatten, make_config
from safex_cli.envs import env_kwargs_said, resolve_task
from safex_cli.errors import SafexError, unknown
from safex_cli.files import Busy, remove_stale
from safex_cli.interrupts import StopRequest
from safex_cli.progress import LineSink, PlainProgress, note, progress_bar
from safex_cli.report.sequential import (
    StoppingRule,
    cell_looks,
    cell_name,
    check_rule,
    keep_rule,
    next_seeds,
)
from safex_cli.storage import DONE
from safex_cli.train import run_dir


@dataclass
class GridSpec:
    tasks: list[str]
    algos: list[str] = field(default_factory=lambda: list(PAPER_ALGOS))  # the paper's three
    seeds: list[int] = field(default_factory=lambda: [0])
    profile: str = "quick"
    experiment: str = "default"
    variants: list[bool] = field(default_factory=lambda: [False, True])  # plain, +safety
    episodes_per_phase: int | None = None
    results: str = "results"
    demos_dir: str = "data/demos"
    set: dict[str, Any] = field(default_factory=dict)  # settings of every run, as for --set
    storage: str | None = None  # runs live there (storage.py); workers work in scratch_dir()
    wandb: str | None = None  # a Weights & Biases project each run is mirrored to
    # the (algorithm, task) cells in their declared order, as "algo/task" (None: tasks x algos);
    # given, they make tasks and algos, and the grid runs them in this order
    cells: list[str] | None = None
    # pretrained safety models, <models_dir>/<task>/safety.pt: none is recorded or pretrained
    models_dir: str | None = None
    # this call's share of the cells ("algo/task", --only; never a grid file's key): only
    # their runs start, the other cells' wait for a later call; the family and rule are unchanged
    only: list[str] | None = None
    # rounds of seeds under the stopping rule (report/sequential.py, docs/statistics.md): the
    # looks replace `seeds`; the family is the grid's cells
    looks: list[int] | None = None
    margin_pct: float = 10.0
    level: float = 0.95
    # the per-run metric the rule decides on: exp_length (a change?) or acc_reward (a cost?)
    metric: str = "exp_length"

    @property
    def rule(self) -> StoppingRule | None:
        """The stopping rule of a grid run in rounds (None otherwise)."""
        if self.looks is None:
            return None
        cells = tuple(cell_name(a, t) for t, a in self.pairs)
        return StoppingRule(tuple(self.looks), cells, self.margin_pct, self.level, self.metric)

    @property
    def pairs(self) -> list[tuple[str, str]]:
        """The grid's (task, algo) cells, in the order it runs them."""
        if self.cells is None:
            return [(t, a) for t in self.tasks for a in self.algos]
        return [(task, algo) for algo, task in (c.split("/", 1) for c in self.cells)]

    @property
    def folder(self) -> Path:
        return Path(self.results) / self.experiment


def reproduce_spec(profile: str) -> GridSpec:
    """What ``safex reproduce --profile <name>`` runs (the profile's tasks, algorithms, seeds)."""
    if profile not in PROFILES:
        raise unknown("profile", profile, PROFILES)
    p = PROFILES[profile]
    return GridSpec(
        tasks=list(p.tasks),
        algos=list(p.algos),
        seeds=list(p.seeds),
        profile=profile,
        experiment=profile,
        demos_dir=f"data/demos/{p.demos or profile}",  # a profile's own, or those it shares
    )


def load_spec(config: Path | None, **flags: Any) -> GridSpec:
    """A grid from a TOML file (keys as GridSpec's fields), with explicit flags on top."""
    values: dict[str, Any] = {}
    if config is not None:
        try:
            values = tomllib.loads(Path(config).read_text())
        except FileNotFoundError:
            raise SafexError(f"{config} does not exist.") from None
        except tomllib.TOMLDecodeError as e:
            raise SafexError(f"{config} is not valid TOML ({e}).") from None
        strange = set(values) - (set(GridSpec.__dataclass_fields__) - {"only"})
        if strange:
            raise SafexError(f"{config} has unknown keys: {', '.join(sorted(strange))}.")
    settings = flatten(values.pop("set", None) or {})
    settings.update(flags.pop("set", None) or {})  # --set on top of the file's [set]
    if values.get("cells") is not None:
        given = [k for k in ("tasks", "algos") if k in values or flags.get(k) is not None]
        if given:
            raise SafexError(
                f"{config} declares its cells: give them without {' or '.join(given)} (a cell "
                "is 'algo/task')."
            )
        values.update(_cells(values["cells"], config))
    values.update({k: v for k, v in flags.items() if v is not None})
    values["set"] = settings
    if not values.get("tasks"):
        raise SafexError("A grid needs tasks: pass --tasks or a --config with 'tasks'.")
    if values.get("looks") is not None and "seeds" in values:
        raise SafexError(
            "A grid in rounds takes each cell's seeds from its looks (0 to n-1): give --rounds "
            "(or looks) without --seeds (or seeds)."
        )
    spec = GridSpec(**values)
    if spec.looks is not None:
        if spec.storage:
            raise SafexError(
                "A grid in rounds reads its finished runs from its results folder: run it "
                "without --storage."
            )
        if sorted(spec.variants) != [False, True]:
            raise SafexError(
                "A grid in rounds compares both arms: its variants are plain and +safety."
            )
        spec.seeds = list(range(max(spec.looks)))
    for algo in spec.algos:
        if algo not in REGISTRY:
            raise unknown("algorithm", algo, REGISTRY)
    if spec.profile not in PROFILES:
        raise unknown("profile", spec.profile, PROFILES)
    spec.tasks = [resolve_task(t).name for t in spec.tasks]
    if spec.wandb is not None:
        from safex_cli.tracking import require_wandb

        require_wandb()
    if not spec.seeds or not all(isinstance(s, int) and s >= 0 for s in spec.seeds):
        raise SafexError(f"seeds must be integers >= 0, not {spec.seeds}.")
    _ = spec.rule  # a rule that cannot work is refused before any work
    if spec.only is not None:
        spec.only = _only(spec)
    if spec.models_dir is not None and True in spec.variants:
        _check_models(spec)
    # the settings every run shares, checked before any work starts
    shared = make_config(
        spec.tasks[0],
        "sac",
        False,
        0,
        spec.profile,
        spec.set,
        f"--set or {config}'s [set]" if config is not None else "--set",
        episodes_per_phase=spec.episodes_per_phase,
    )
    rule = spec.rule
    if rule is not None and rule.asks_cost and shared.phases != "both":
        raise SafexError(
            f"A rule on acc_reward decides on the task phase, which these runs do not play "
            f"(phases = {shared.phases}): set phases=both, or decide on exp_length."
        )
    return spec


def _cells(cells: Any, config: Path | None) -> dict[str, list[str]]:
    """A grid file's declared cells ("algo/task"), checked and spelled as the tool spells them,
    with the tasks and algorithms they make (in order of first appearance)."""
    if not isinstance(cells, list) or not cells:
        raise SafexError(f"{config}: cells must be a list of 'algo/task', e.g. 'sac/hopper'.")
    out = []
    for cell in cells:
        if not isinstance(cell, str) or cell.count("/") != 1:
            raise SafexError(f"{config}: the cell {cell!r} is not 'algo/task' (e.g. 'sac/hopper').")
        algo, task = cell.split("/")
        if algo not in REGISTRY:
            raise unknown("algorithm", algo, REGISTRY)
        out.append(cell_name(algo, resolve_task(task).name))
    if len(set(out)) != len(out):
        raise SafexError(f"{config} declares a cell twice: {', '.join(out)}.")
    pairs = [c.split("/") for c in out]
    return {
        "cells": out,
        "tasks": list(dict.fromkeys(t for _, t in pairs)),
        "algos": list(dict.fromkeys(a for a, _ in pairs)),
    }


def _only(spec: GridSpec) -> list[str]:
    """--only's cells, spelled as the tool spells them, each a cell of the grid."""
    declared = [cell_name(a, t) for t, a in spec.pairs]
    named = []
    for cell in spec.only or []:
        algo, _, task = cell.partition("/")
        try:
            named.append(cell_name(algo, resolve_task(task).name))
        except SafexError:
            named.append(cell)
    unknown_cells = [c for c in named if c not in declared]
    if unknown_cells or not named:
        raise SafexError(
            f"--only takes cells of this grid ({', '.join(declared)}), not "
            f"'{', '.join(unknown_cells) or 'nothing'}'."
        )
    return list(dict.fromkeys(named))


def _check_models(spec: GridSpec) -> None:
    """Every task of a grid with ``models_dir`` has its model there: a safety model for that
    task, pretrained on demonstrations made with the grid's environment arguments."""
    from safex_cli.safety.model import load_safety_model

    for task in spec.tasks:
        model = Path(spec.models_dir) / task / "safety.pt"
        t = resolve_task(task)
        env_kwargs = make_config(task, "sac", True, 0, spec.profile, spec.set).env_kwargs
        load_safety_model(model, t.env_id, t.obs_dim, env_kwargs=env_kwargs)


def scratch_dir() -> Path:
    """Where a worker keeps the runs it works on when they live in storage (``SAFEX_SCRATCH``,
    else the temporary folder): the same path on every node, so a run's config.json holds the
    same paths wherever it resumes."""
    return Path(os.environ.get("SAFEX_SCRATCH") or Path(tempfile.gettempdir()) / "safex-scratch")


def round_seeds(spec: GridSpec) -> tuple[dict[tuple[str, str], list[int]], list[str]]:
    """For a grid in rounds, the seeds each (task, algo) cell runs in this round, from its
    finished runs: 0..n-1 for the look it needs next (the first look's, or the next one while
    it is undecided), none once it is decided or past its last look; and a line per cell saying
    where it stands. A grid not in rounds: every cell its seeds, no lines. With ``spec.only``,
    the other cells run nothing in this call."""
    if spec.rule is not None:
        check_rule(spec.rule, spec.folder)  # a damaged or another rule: refused before planning
    seeds, lines = _round_seeds(spec)
    if spec.only is None:
        return seeds, lines
    named = {(t, a): cell_name(a, t) in spec.only for t, a in seeds}
    waiting = [cell_name(a, t) for (t, a), s in seeds.items() if s and not named[(t, a)]]
    if waiting:
        lines.append(f"this call starts {', '.join(spec.only)} only; {', '.join(waiting)} wait")
    return {pair: (s if named[pair] else []) for pair, s in seeds.items()}, lines


def _round_seeds(spec: GridSpec) -> tuple[dict[tuple[str, str], list[int]], list[str]]:
    rule = spec.rule
    if rule is None:
        return {pair: list(spec.seeds) for pair in spec.pairs}, []
    from safex_cli.report.metrics import find_runs, per_run_table
    from safex_cli.report.stats import paper_change

    runs, _ = find_runs(spec.folder) if spec.folder.is_dir() else ([], [])
    looks = cell_looks(rule, per_run_table(runs), paper_change)
    seeds, lines = {}, []
    for task, algo in spec.pairs:
        cell = cell_name(algo, task)
        look = looks[cell]
        n = next_seeds(rule, look)
        seeds[(task, algo)] = list(range(n)) if n is not None else []
        now = "no complete look yet" if look is None else (
            f"at {look.n} seeds: {look.decision}, "
            + ("Acc Reward " if rule.asks_cost else "")
            + "{:+.1f}% [{:+.1f}%, {:+.1f}%]".format(*look.change_pct)
        )  # fmt: skip
        then = f"runs seeds 0-{n - 1}" if n is not None else "runs nothing more"
        lines.append(f"{cell}: {now}; {then}")
    return seeds, lines


def plan(
    spec: GridSpec, models: dict[str, str], cells: dict[tuple[str, str], list[int]] | None = None
) -> list[dict[str, Any]]:
    """One job per run: the arguments of ``train.start_run`` and the run directory, for the
    seeds ``cells`` gives each (task, algo) (by default :func:`round_seeds`': a grid in rounds
    runs this round's), cell by cell in the grid's order, a seed's arms side by side (two
    workers run them together, on one machine)."""
    jobs = []
    root = scratch_dir() if spec.storage else Path(spec.results)
    cells = cells if cells is not None else round_seeds(spec)[0]
    for task, algo in spec.pairs:
        for seed in cells[(task, algo)]:
            for safety in spec.variants:
                out = run_dir(spec.experiment, task, algo, safety, seed, root)
                model = models.get(task) if safety else None
                job = {
                    "task": task,
                    "algo": algo,
                    "safety": safety,
                    "seed": seed,
                    "profile": spec.profile,
                    "experiment": spec.experiment,
                    "out": str(out),
                    "episodes_per_phase": spec.episodes_per_phase,
                    "safety_model": model,
                    "settings": spec.set,
                    "storage": spec.storage,
                    "wandb": spec.wandb,
                }
                if spec.storage:  # the run's key in storage, and where that is
                    key = run_dir(spec.experiment, task, algo, safety, seed, Path())
                    job["key"] = key.as_posix()
                    job["where"] = f"{spec.storage.rstrip('/')}/{job['key']}"
                if spec.storage and model:  # each worker fetches the model from storage
                    key = f"_models/{spec.experiment}/{task}/safety.pt"
                    job.update(safety_model=str(scratch_dir() / key), model_key=key)
                jobs.append(job)
    return jobs


def upload_models(spec: GridSpec, models: dict[str, str]) -> None:
    """With storage, the pretrained models go there, for workers that have no copy."""
    from safex_cli.storage import Storage

    store = Storage(spec.storage)
    for task, path in models.items():
        store.put(Path(path), f"_models/{spec.experiment}/{task}/safety.pt")


SUMS_FILE = "SHA256SUMS"  # in a demos_dir: the digests of the demonstrations an experiment made


def _check_committed(demos: Path) -> None:
    """A demos_dir whose ``SHA256SUMS`` names ``demos`` holds an experiment's demonstrations,
    made once (the files stay outside git, their digests and models are committed): where the
    file is missing or another, the grid refuses to make a new demonstrator, demonstration set or
    model, which would give the experiment's runs other models than its committed ones."""
    from safex_cli.safety.model import file_sha256

    sums = demos.parent / SUMS_FILE
    if not sums.is_file():
        return
    named = {}
    for line in sums.read_text().splitlines():
        digest, _, name = line.partition("  ")
        named[name.strip()] = digest.strip()
    if demos.name not in named:
        return
    state = None
    if not demos.is_file():
        state = "missing"
    elif file_sha256(demos) != named[demos.name]:
        state = "not the file"
    if state is not None:
        raise SafexError(
            f"{demos} is {state} {sums} names, and this experiment's demonstrations are made "
            "once: the grid makes no new demonstrator, demonstrations or model for it; run it "
            "on its committed models with --models-dir DIR (the folder of <task>/safety.pt)."
        )


def prepare_tasks(
    spec: GridSpec, progress: bool = True, tasks: list[str] | None = None
) -> dict[str, str]:
    """Each task's safety model (of ``tasks``, by default the grid's): with ``models_dir``, the
    one there (``load_spec`` checked it); else record (or reuse) its demonstrations and
    pretrain it once."""
    from safex_cli.demonstrators import record_demos
    from safex_cli.demos.store import read_attrs, terminal_reading
    from safex_cli.demos.whole import incomplete
    from safex_cli.safety.model import pretrain

    models: dict[str, str] = {}
    if True not in spec.variants:
        return models
    tasks = spec.tasks if tasks is None else tasks
    if spec.models_dir is not None:  # made once, elsewhere (checked by load_spec)
        return {task: str(Path(spec.models_dir) / task / "safety.pt") for task in tasks}
    episodes = PROFILES[spec.profile].demo_episodes
    steps = PROFILES[spec.profile].demonstrator_steps
    for task in tasks:
        cfg = make_config(task, "sac", True, 0, spec.profile, spec.set)
        demos = Path(spec.demos_dir) / f"{task}.h5"
        _check_committed(demos)
        reading = cfg.shaping.terminal_label  # "model": whatever the demonstrations say
        cut_short = demos.exists() and incomplete(read_attrs(demos), demos) is not None
        if cut_short:  # a stopped recording, or an unfinished demonstrator's: not reused
            note(
                f"{demos} is not whole (stopped, or of an unfinished demonstrator): "
                "recording it again."
            )
        if not demos.exists() or cut_short:
            record_demos(
                task, episodes, "sac", 0, demos, force=cut_short, demonstrator_steps=steps,
                progress=progress, terminal_label="zero" if reading == "model" else reading,
                env_kwargs=cfg.env_kwargs, threads=cfg.threads,
            )  # fmt: skip
        attrs = read_attrs(demos)
        made_in = json.loads(attrs.get("env_kwargs") or "{}")
        if made_in != cfg.env_kwargs:
            raise SafexError(
                f"{demos} holds demonstrations of {task} with "
                f"{env_kwargs_said(made_in)}, but the grid runs it with "
                f"{env_kwargs_said(cfg.env_kwargs)}: give the grid "
                "another demos_dir."
            )
        found = terminal_reading(attrs, demos)
        if reading not in ("model", found):
            raise SafexError(
                f"{demos} labels its final observations '{found}', but the grid sets "
                f"shaping.terminal_label={reading}: give the grid another demos_dir, or relabel "
                f"the file with safex label --terminal-label {reading}."
            )
        result = pretrain(
            demos,
            epochs=cfg.pretrain_epochs,
            val_every=cfg.val_every,
            batch_size=cfg.pretrain_batch_size,
            lr=cfg.pretrain_lr,
            val_episodes=min(10, max(1, episodes // 10)),
            progress=progress,
            reuse=True,
            threads=cfg.threads,
        )
        models[task] = str(result.model_path)
    return models


# A grid's worker process learns from this event when its grid is asked to stop, and sends its
# runs' progress lines to the grid's driver through this queue (None: the driver shows a bar).
_STOP: Any = None
_LINES: Any = None


def _init_worker(stop, lines) -> None:
    """In each pool worker: the grid's stop event and line queue; signals are the grid's."""
    global _STOP, _LINES
    _STOP, _LINES = stop, lines
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)


def execute(
    job: dict[str, Any],
    threads: int = 1,
    should_stop: Callable[[], bool] | None = None,
    progress: bool | LineSink | None = None,
) -> dict[str, Any]:
    """Run (resume, or skip) one job; never raises: failures come back as a status.

    ``should_stop`` (by default the pool worker's stop event) is asked before the run starts
    and after each of its episodes: a stopped grid checkpoints its runs and starts no more.
    ``progress`` (by default the pool worker's line queue, if any): where the run's plain
    progress lines go; False for none.
    """
    from safex_cli.train import RunExists

    if should_stop is None and _STOP is not None:
        should_stop = _STOP.is_set
    if progress is None:
        progress = _LINES.put if _LINES is not None else False
    out = Path(job["out"])
    # episodes: only a run that played in this grid has a count
    summary = {**job, "status": "", "reason": "", "episodes": None}
    try:
        store, key = None, None
        if job.get("storage"):
            from safex_cli.storage import Storage

            store, key = Storage(job["storage"]), job["key"]
        if store.exists(f"{key}/{DONE}") if store else (out / DONE).exists():
            return {**summary, "status": "skipped"}
        if should_stop is not None and should_stop():
            return {**summary, "status": "not started"}
        if store is not None and job.get("model_key"):
            store.get(job["model_key"], Path(job["safety_model"]))
        resume = store.exists(f"{key}/checkpoint.pt") if store else (out / "checkpoint.pt").exists()
        try:
            r = _start(job, out, resume, threads, progress, should_stop)
        except RunExists as e:
            # another grid on this experiment finished or stopped the run between the look
            # above and the lock the run takes: what the lock holder finds is what counts
            if e.finished:
                return {**summary, "status": "skipped"}
            if resume:
                raise
            resume = True
            r = _start(job, out, resume, threads, progress, should_stop)
        status = "done" if r.finished else "interrupted"
        return {**summary, "status": status, "episodes": r.episodes, "resumed": resume}
    except Busy as e:  # another grid (or a safex train) has this run: it is theirs
        return {**summary, "status": "busy", "reason": str(e)}
    except SafexError as e:
        return {**summary, "status": "failed", "reason": str(e)}
    except Exception as e:  # a bug or a crash in one run must not stop the grid
        return {
            **summary,
            "status": "failed",
            "reason": f"{type(e).__name__}: {e} ({traceback.format_exc(limit=1).strip()})",
        }


def _start(job: dict[str, Any], out: Path, resume: bool, threads: int, progress, should_stop):
    """Start the job's run at ``out``, or resume it (its saved config then authoritative)."""
    from safex_cli.train import start_run

    overrides: dict[str, Any] = {"threads": threads}
    if not resume:
        overrides["episodes_per_phase"] = job["episodes_per_phase"]
        overrides["safety_model"] = job["safety_model"]
    return start_run(
        job["task"],
        job["algo"],
        job["safety"],
        job["seed"],
        None if resume else job["profile"],
        out,
        experiment=job.get("experiment", "default"),
        resume=resume,
        progress=progress,
        should_stop=should_stop,
        settings=job.get("settings"),
        storage=job.get("storage"),
        wandb=job.get("wandb"),
        **overrides,
    )


def _default_workers() -> int:
    return max(1, os.cpu_count() or 1)


def run_grid(
    spec: GridSpec,
    executor: str = "local",
    workers: int | None = None,
    address: str | None = None,
    progress: bool = True,
    retries: int = 2,
    announce: Callable[[dict], None] | None = None,
) -> list[dict[str, Any]]:
    """Prepare the tasks, then run every job of the grid; returns one summary per run.

    On Ray, a run whose worker dies (killed, its node lost) is tried again up to ``retries``
    times, resuming from its last checkpoint (with ``spec.storage``, from storage's copy).
    ``announce(cells)``, if given, is called once the options are checked and before any work,
    with this round's seeds of each cell (``safex grid`` prints its price there)."""
    if executor not in ("local", "ray"):
        raise unknown("executor", executor, ["local", "ray"])
    if workers is not None and workers < 1:
        raise SafexError(f"--workers must be at least 1, not {workers}.")
    workers = workers or _default_workers()
    if spec.rule is not None:
        keep_rule(spec.rule, spec.folder)  # before any run: the rule is declared first
    cells, lines = round_seeds(spec)
    if announce is not None:
        announce(cells)
    for line in lines:
        note(line)
    if spec.rule is not None and not any(cells.values()):
        which = "every cell" if spec.only is None else f"{', '.join(spec.only)}: each"
        note(f"{which} is decided or past its last look: this round runs nothing")
        return []
    running = list(dict.fromkeys(task for (task, _), seeds in cells.items() if seeds))
    models = prepare_tasks(spec, progress, running)
    if spec.storage:
        upload_models(spec, models)
    jobs = plan(spec, models, cells)
    threads = max(1, _default_workers() // workers)  # workers x threads = cores: no fighting
    if executor == "ray":
        return _run_ray(jobs, workers, threads, address, progress, retries)
    results = []
    ctx = get_context("spawn")
    stop = ctx.Event()
    display = progress_bar(progress)
    # without a terminal each run's lines go to the driver's log; on one, the grid's bar alone
    sink = display.sink if isinstance(display, PlainProgress) else None
    # Ctrl-C: every running run finishes its episode and checkpoints, and no more start; a second
    # stops at once, costing at most the episodes since each run's last checkpoint
    with display as bar, StopRequest(stop) as stopper, Relay(ctx, sink) as relay:
        task = bar.add_task(
            f"grid {spec.experiment}", total=len(jobs), stats="", every=1, seconds=0
        )
        if workers == 1:
            for job in jobs:
                results.append(execute(job, threads, stop.is_set, sink or False))
                bar.update(task, advance=1, stats=_stats(results))
            return results
        with ProcessPoolExecutor(
            workers, mp_context=ctx, initializer=_init_worker, initargs=(stop, relay.queue)
        ) as pool:
            futures = {pool.submit(execute, job, threads): job for job in jobs}
            stopper.on_stop = lambda: [f.cancel() for f in futures]
            stopper.on_kill = lambda: _kill_workers(pool, futures)
            for future in as_completed(futures):
                try:
                    results.append(future.result())
                except CancelledError:
                    results.append({**futures[future], "status": "not started", "reason": ""})
                bar.update(task, advance=1, stats=_stats(results))
    return sorted(results, key=lambda r: r["out"])


def _kill_workers(pool: ProcessPoolExecutor, futures: dict) -> None:
    """The second Ctrl-C: kill the pool's workers at once, then clear the temporary files
    that the runs they were writing can no longer remove themselves (a SIGKILL runs no
    cleanup); each run keeps its last checkpoint."""
    # read before the kill: the pool then marks their futures broken, no longer running
    running = [Path(job["out"]) for future, job in futures.items() if future.running()]
    workers = list(pool._processes.values())
    for worker in workers:
        worker.kill()
    for worker in workers:
        worker.join(timeout=10)
    for out in running:
        remove_stale(out)


class Relay:
    """The driver's end of the pool workers' progress lines: a thread that prints what they
    put on ``queue`` (None when there is no ``sink``: nothing is relayed)."""

    def __init__(self, ctx, sink: LineSink | None):
        self.sink = sink
        self.queue = ctx.Queue() if sink is not None else None
        self._thread: threading.Thread | None = None

    def __enter__(self) -> Relay:
        if self.queue is not None:
            self._thread = threading.Thread(target=self._relay, daemon=True)
            self._thread.start()
        return self

    def _relay(self) -> None:
        try:
            while (line := self.queue.get()) is not None:
                self.sink(line)
        except Exception:  # the queue broke with a killed worker, or stderr closed at exit:
            return  # progress lines end there, the grid goes on

    def __exit__(self, exc_type, *exc) -> None:
        if self._thread is not None:
            self.queue.put(None)  # after every worker's lines: the pool has shut down
            if exc_type is None:  # a killed worker may have left the queue unreadable
                self._thread.join(timeout=10)


STATUSES = ("done", "skipped", "interrupted", "not started", "busy", "failed")


def _stats(results: list[dict]) -> str:
    counts = {s: sum(r["status"] == s for r in results) for s in STATUSES}
    return "  ".join(f"{k} {v}" for k, v in counts.items() if v)


def _run_ray(jobs, workers: int, threads: int, address: str | None, progress: bool, retries: int):
    try:
        import ray
    except ImportError:
        raise SafexError("--executor ray needs Ray: install safex with the 'ray' extra.") from None
    started_here = not ray.is_initialized()
    if started_here:
        if address:
            ray.init(address=address, log_to_driver=False)
        else:  # a local Ray started by this command
            ray.init(num_cpus=workers * threads, include_dashboard=False, log_to_driver=False)
    flag = ray.remote(num_cpus=0)(GridChannel).remote()
    display = progress_bar(progress)
    plain = isinstance(display, PlainProgress)  # no terminal: each run's lines in the log

    def relay() -> None:
        for line in ray.get(flag.take.remote()) if plain else []:
            display.sink(line)

    # retried only when the worker process dies: execute() itself never raises
    remote = ray.remote(num_cpus=threads, max_retries=retries)(_execute_on_ray)
    try:
        refs = {remote.remote(job, threads, flag, plain): job for job in jobs}
        results = []
        pending = list(refs)
        with display as bar, StopRequest(_RayEvent(flag)) as stopper:
            stopper.on_kill = lambda: [ray.cancel(r, force=True) for r in pending]
            task = bar.add_task("grid (ray)", total=len(refs), stats="", every=1, seconds=0)
            while pending:
                ready, pending = ray.wait(pending, num_returns=1, timeout=1.0)
                relay()
                for ref in ready:
                    try:
                        results.append(ray.get(ref))
                    except Exception as e:  # the worker died, and went on dying when retried
                        reason = f"its worker died {retries + 1} times ({type(e).__name__})"
                        results.append({**refs[ref], "status": "failed", "reason": reason})
                bar.update(task, advance=len(ready), stats=_stats(results))
            relay()  # the last runs' last lines
    finally:
        if started_here:
            ray.shutdown()
    return sorted(results, key=lambda r: r["out"])


class GridChannel:
    """A Ray actor: the grid's stop request, where every task of the grid can read it, and the
    runs' progress lines, which the driver takes and prints."""

    def __init__(self) -> None:
        self.stopped = False
        self.lines: list[str] = []

    def set(self) -> None:
        self.stopped = True

    def is_set(self) -> bool:
        return self.stopped

    def say(self, line: str) -> None:
        self.lines.append(line)

    def take(self) -> list[str]:
        lines, self.lines = self.lines, []
        return lines


class _RayEvent:
    """The driver's view of a :class:`GridChannel`: the flag a
    :class:`~safex_cli.interrupts.StopRequest` sets."""

    def __init__(self, flag) -> None:
        self.flag, self._set = flag, False

    def is_set(self) -> bool:
        return self._set

    def set(self) -> None:
        import ray

        self._set = True
        ray.get(self.flag.set.remote())


def _execute_on_ray(job: dict[str, Any], threads: int, channel, lines: bool) -> dict[str, Any]:
    """:func:`execute` in a Ray task: the grid's channel says when to stop, not the signals a
    terminal's Ctrl-C sends to every process of its group (they are the driver's to handle),
    and with ``lines`` takes the run's progress lines to the driver."""
    import ray

    with contextlib.suppress(ValueError):  # a task outside the worker's main thread
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    progress = (lambda line: channel.say.remote(line)) if lines else False
    return execute(job, threads, lambda: ray.get(channel.is_set.remote()), progress)
