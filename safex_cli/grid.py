"""Many runs: tasks x algorithms x {plain, +safety} x seeds, on a local process pool or on Ray.

Per task, the demonstrations are recorded (with a freshly trained SAC demonstrator) or reused,
and the safety model is pretrained once and shared by that task's safety runs. A run that has
``done`` is skipped, an interrupted one is resumed, and a failing one is reported while the
others go on. Each run writes its own run directory, so the report reads the same files whether
the runs were made here or on a Ray worker elsewhere.
"""

from __future__ import annotations

import os
import traceback
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import tomllib

from safex_cli.envs import resolve_task
from safex_cli.errors import SafexError
from safex_cli.progress import progress_bar
from safex_cli.train import ALGOS, PROFILES, run_dir

# Demonstrations per profile: episodes to record and steps to train their SAC demonstrator.
DEMOS = {"paper": (100, 20_000), "medium": (100, 5000), "quick": (20, 3000), "smoke": (12, 300)}


@dataclass
class GridSpec:
    tasks: list[str]
    algos: list[str] = field(default_factory=lambda: list(ALGOS))
    seeds: list[int] = field(default_factory=lambda: [0])
    profile: str = "quick"
    experiment: str = "default"
    variants: list[bool] = field(default_factory=lambda: [False, True])  # plain, +safety
    episodes_per_phase: int | None = None
    results: str = "results"
    demos_dir: str = "data/demos"


# What `safex reproduce` runs: the tasks, algorithms and seeds of each profile, both variants.
REPRODUCE = {
    "paper": (["hopper", "walker2d", "humanoid", "idp"], list(ALGOS), [0, 1, 2, 3, 4]),
    "medium": (["hopper", "walker2d"], ["sac"], [0, 1, 2, 3, 4]),
    "quick": (["hopper"], list(ALGOS), [0, 1]),
    "smoke": (["hopper"], list(ALGOS), [0]),
}


def reproduce_spec(profile: str) -> GridSpec:
    if profile not in REPRODUCE:
        raise SafexError(f"Unknown profile '{profile}': use one of {', '.join(REPRODUCE)}.")
    tasks, algos, seeds = REPRODUCE[profile]
    return GridSpec(
        tasks=tasks,
        algos=algos,
        seeds=seeds,
        profile=profile,
        experiment=profile,
        demos_dir=f"data/demos/{profile}",  # each profile's demonstrations are its own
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
        unknown = set(values) - set(GridSpec.__dataclass_fields__)
        if unknown:
            raise SafexError(f"{config} has unknown keys: {', '.join(sorted(unknown))}.")
    values.update({k: v for k, v in flags.items() if v is not None})
    if not values.get("tasks"):
        raise SafexError("A grid needs tasks: pass --tasks or a --config with 'tasks'.")
    spec = GridSpec(**values)
    for algo in spec.algos:
        if algo not in ALGOS:
            raise SafexError(f"Unknown algorithm '{algo}': use one of {', '.join(ALGOS)}.")
    if spec.profile not in PROFILES:
        raise SafexError(f"Unknown profile '{spec.profile}': use one of {', '.join(PROFILES)}.")
    spec.tasks = [resolve_task(t).name for t in spec.tasks]
    return spec


def plan(spec: GridSpec, models: dict[str, str]) -> list[dict[str, Any]]:
    """One job per run: the arguments of ``train.start_run`` and the run directory."""
    jobs = []
    for task in spec.tasks:
        for algo in spec.algos:
            for safety in spec.variants:
                for seed in spec.seeds:
                    out = run_dir(spec.experiment, task, algo, safety, seed, Path(spec.results))
                    jobs.append(
                        {
                            "task": task,
                            "algo": algo,
                            "safety": safety,
                            "seed": seed,
                            "profile": spec.profile,
                            "out": str(out),
                            "episodes_per_phase": spec.episodes_per_phase,
                            "safety_model": models.get(task) if safety else None,
                        }
                    )
    return jobs


def prepare_tasks(spec: GridSpec, progress: bool = True) -> dict[str, str]:
    """Record (or reuse) each task's demonstrations and pretrain its safety model once."""
    from safex_cli.demos.record import record_demos
    from safex_cli.safety.model import pretrain

    models: dict[str, str] = {}
    if True not in spec.variants:
        return models
    episodes, steps = DEMOS[spec.profile]
    prof = PROFILES[spec.profile]
    for task in spec.tasks:
        demos = Path(spec.demos_dir) / f"{task}.h5"
        if not demos.exists():
            record_demos(
                task, episodes, "sac", 0, demos, demonstrator_steps=steps, progress=progress
            )
        result = pretrain(
            demos,
            epochs=prof["pretrain_epochs"],
            val_every=prof["val_every"],
            val_episodes=min(10, max(1, episodes // 10)),
            progress=progress,
            reuse=True,
        )
        models[task] = str(result.model_path)
    return models


def execute(job: dict[str, Any], threads: int = 1) -> dict[str, Any]:
    """Run (resume, or skip) one job; never raises: failures come back as a status."""
    from safex_cli.train import start_run

    out = Path(job["out"])
    summary = {**job, "status": "", "reason": "", "episodes": 0}
    try:
        if (out / "done").exists():
            return {**summary, "status": "skipped"}
        resume = (out / "checkpoint.pt").exists()
        overrides = {
            "threads": threads,
            "episodes_per_phase": job["episodes_per_phase"],
            "safety_model": job["safety_model"],
        }
        if resume:
            overrides = {"threads": threads}
        r = start_run(
            job["task"],
            job["algo"],
            job["safety"],
            job["seed"],
            None if resume else job["profile"],
            out,
            resume=resume,
            progress=False,
            **overrides,
        )
        status = "done" if r.finished else "interrupted"
        return {**summary, "status": status, "episodes": r.episodes, "resumed": resume}
    except SafexError as e:
        return {**summary, "status": "failed", "reason": str(e)}
    except Exception as e:  # a bug or a crash in one run must not stop the grid
        return {
            **summary,
            "status": "failed",
            "reason": f"{type(e).__name__}: {e} ({traceback.format_exc(limit=1).strip()})",
        }


def _default_workers() -> int:
    return max(1, os.cpu_count() or 1)


def run_grid(
    spec: GridSpec,
    executor: str = "local",
    workers: int | None = None,
    address: str | None = None,
    progress: bool = True,
) -> list[dict[str, Any]]:
    """Prepare the tasks, then run every job of the grid; returns one summary per run."""
    if executor not in ("local", "ray"):
        raise SafexError(f"Unknown executor '{executor}': use local or ray.")
    workers = workers or _default_workers()
    models = prepare_tasks(spec, progress)
    jobs = plan(spec, models)
    threads = max(1, _default_workers() // workers)  # workers x threads = cores: no fighting
    if executor == "ray":
        return _run_ray(jobs, workers, threads, address, progress)
    results = []
    with progress_bar(progress) as bar:
        task = bar.add_task(f"grid {spec.experiment}", total=len(jobs), stats="")
        if workers == 1:
            for job in jobs:
                results.append(execute(job, threads))
                bar.update(task, advance=1, stats=_stats(results))
            return results
        with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
            futures = [pool.submit(execute, job, threads) for job in jobs]
            for future in as_completed(futures):
                results.append(future.result())
                bar.update(task, advance=1, stats=_stats(results))
    return sorted(results, key=lambda r: r["out"])


def _stats(results: list[dict]) -> str:
    counts = {s: sum(r["status"] == s for r in results) for s in ("done", "skipped", "failed")}
    return "  ".join(f"{k} {v}" for k, v in counts.items())


def _run_ray(jobs, workers: int, threads: int, address: str | None, progress: bool):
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
    remote = ray.remote(num_cpus=threads, max_retries=0)(execute)
    try:
        refs = [remote.remote(job, threads) for job in jobs]
        results = []
        with progress_bar(progress) as bar:
            task = bar.add_task("grid (ray)", total=len(refs), stats="")
            pending = list(refs)
            while pending:
                ready, pending = ray.wait(pending, num_returns=1)
                for ref in ready:
                    try:
                        results.append(ray.get(ref))
                    except Exception as e:  # the worker itself died
                        results.append({"out": "?", "status": "failed", "reason": str(e)})
                bar.update(task, advance=len(ready), stats=_stats(results))
    finally:
        if started_here:
            ray.shutdown()
    return sorted(results, key=lambda r: r["out"])
