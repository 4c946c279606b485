"""Demonstrators: the policies demonstrations are recorded with, and recording with them.

This sits above ``demos`` and ``train``: a demonstration file knows nothing of training, and a
demonstrator is a training run. ``random`` is uniform actions; ``sac`` a SAC agent trained on the
spot for ``demonstrator_steps`` (the paper's non-optimal demonstrator); a path, the policy of
that run directory or checkpoint.

A ``sac`` demonstrator lives in ``data/demonstrators/<task>-sac-<steps>-seed-<seed>-<digest>``,
the digest that of its whole configuration (its threads included: they change the numbers), so
that it is reused only by a recording that asks for the same settings. A demonstrator stopped
(Ctrl-C, SIGTERM) keeps its checkpoint and records nothing: the same command resumes its
training, then records. What made the demonstrations goes into the file's attributes
(:func:`describe`): the steps the demonstrator trained, whether it finished, its settings.
"""

from __future__ import annotations

import csv
import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from safex_cli.checkpoints import read_config
from safex_cli.config import DEFAULT_THREADS, RunConfig, demonstrator_config
from safex_cli.demos.record import Policy, record_episodes
from safex_cli.demos.store import TERMINATIONS, refuse_existing, success_refusal
from safex_cli.envs import Task, check_env_kwargs, make_env, resolve_task
from safex_cli.errors import Interrupted, SafexError, unknown
from safex_cli.files import exclusive
from safex_cli.policies import load_policy
from safex_cli.safety.labels import TERMINAL_LABELS
from safex_cli.tasks import TASKS
from safex_cli.train import train


@dataclass
class Demonstrator:
    """A policy and what a demonstration file says of it (``demonstrator_*`` attributes)."""

    act: Policy
    attrs: dict[str, Any] = field(default_factory=dict)


def demonstrator_dir(cfg: RunConfig, root: Path = Path("data/demonstrators")) -> Path:
    """Where the demonstrator of ``cfg`` trains: its task, steps and seed, and the digest of its
    whole configuration."""
    text = json.dumps(asdict(cfg), sort_keys=True)
    digest = hashlib.sha256(text.encode()).hexdigest()[:10]
    return (
        root / f"{resolve_task(cfg.env_id).name}-sac-{cfg.max_env_steps}-seed-{cfg.seed}-{digest}"
    )


def trained_steps(run: Path) -> int:
    """The environment steps a run's ``episodes.csv`` has logged (0 before its first episode)."""
    path = run / "episodes.csv"
    if not path.is_file():
        return 0
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    return int(rows[-1]["env_steps"]) if rows else 0


def train_demonstrator(
    task: str,
    steps: int,
    seed: int,
    root: Path = Path("data/demonstrators"),
    progress: bool = True,
    env_kwargs: dict[str, Any] | None = None,
    threads: int = DEFAULT_THREADS,
    settings: dict[str, Any] | None = None,
) -> Demonstrator:
    """Train SAC for ``steps`` environment steps (a finished one of the same configuration is
    reused, a stopped one resumed) and return its stochastic policy: the paper's non-optimal
    demonstrator.

    Raises:
        Interrupted: Ctrl-C or SIGTERM stopped the training (its checkpoint stays).
    """
    cfg = demonstrator_config(task, steps, seed, env_kwargs, threads, settings)
    out = demonstrator_dir(cfg, root)
    if not (out / "done").exists():
        result = train(cfg, out, resume=(out / "checkpoint.pt").exists(), progress=progress)
        if not result.finished:
            raise Interrupted(
                f"stopped training the demonstrator {out} at {result.env_steps} of its {steps} "
                "steps, and recorded nothing: the same command resumes its training, then records."
            )
    saved = read_config(out)
    if asdict(saved) != asdict(cfg):  # a digest's collision, or a folder edited by hand
        raise SafexError(f"{out} holds a demonstrator of other settings than asked: remove it.")
    attrs = {
        "demonstrator_run": str(out),
        "demonstrator_steps": trained_steps(out),
        "demonstrator_steps_asked": steps,
        "demonstrator_finished": True,
        "demonstrator_seed": seed,
        "demonstrator_settings": json.dumps(asdict(cfg), sort_keys=True),
    }
    return Demonstrator(load_policy(out, cfg.env_id), attrs)


def make_policy(
    name: str,
    task: Task,
    seed: int,
    demonstrator_steps: int = 20_000,
    env_kwargs: dict[str, Any] | None = None,
    threads: int = DEFAULT_THREADS,
    progress: bool = True,
    settings: dict[str, Any] | None = None,
) -> Demonstrator:
    """Look a policy up: ``random``, ``sac``, or a run directory / checkpoint (``settings``:
    the ``sac`` demonstrator's, refused for the others)."""
    if settings and name != "sac":
        raise SafexError("--set gives the settings of a demonstrator: it needs --policy sac.")
    if name == "random":
        space = make_env(task, env_kwargs=env_kwargs).action_space
        space.seed(seed)
        return Demonstrator(lambda obs: space.sample())
    if name == "sac":
        return train_demonstrator(
            task.name, demonstrator_steps, seed, progress=progress, env_kwargs=env_kwargs,
            threads=threads, settings=settings,
        )  # fmt: skip
    path = Path(name)
    if path.exists():
        run = path.parent if path.is_file() else path
        act = load_policy(path, task.env_id, env_kwargs=env_kwargs or {})
        attrs = {
            "demonstrator_run": str(run.resolve()),
            "demonstrator_steps": trained_steps(run),
            "demonstrator_finished": (run / "done").exists(),
            "demonstrator_settings": json.dumps(asdict(read_config(run)), sort_keys=True),
        }
        return Demonstrator(act, attrs)
    raise SafexError(
        f"Unknown policy '{name}': use random, sac, or the path of a run directory or checkpoint."
    )


def check_termination(task: Task, termination: str) -> None:
    """Refuse a termination meaning the safety formula cannot serve: ``success`` (its goal
    would be the least safe state), and any but ``failure`` for a task safex knows falls."""
    if termination not in TERMINATIONS:
        raise unknown("termination meaning", termination, TERMINATIONS)
    if termination == "failure":
        return
    if task.name in TASKS:
        raise SafexError(
            f"{task.name}'s episodes terminate when it falls: --termination {termination} does "
            "not apply to it."
        )
    raise SafexError(success_refusal(f"--termination {termination} for {task.env_id}"))


def record_demos(
    task_name: str,
    episodes: int = 100,
    policy: str = "random",
    seed: int = 0,
    out: Path | None = None,
    force: bool = False,
    demonstrator_steps: int = 20_000,
    progress: bool = True,
    terminal_label: str = "zero",
    env_kwargs: dict[str, Any] | None = None,
    threads: int = DEFAULT_THREADS,
    settings: dict[str, Any] | None = None,
    termination: str = "failure",
) -> Path:
    """``safex record-demos``: ``episodes`` demonstrations of ``policy`` on a task, in a labelled
    HDF5 file (default ``data/demos/<task>.h5``); returns its path. ``threads``: torch's, for
    the demonstrator's training and the recording; ``settings``: the ``sac`` demonstrator's
    (``--set``, as ``safex train`` takes them); ``termination``: what the task's termination
    means (``demos.store.TERMINATIONS``), kept in the file: ``success`` is refused before any
    work, as is any other reading for the tasks whose termination safex knows is a fall.

    The output is locked and checked before a demonstrator is trained, so a busy or existing
    file is refused at once. Episodes are flushed as they finish: an interrupted recording
    keeps them, and the file says how many were asked for (``episodes_asked``).

    Raises:
        Interrupted: Ctrl-C or SIGTERM stopped the demonstrator's training (no file is written)
            or the recording (the file holds the episodes it finished).
    """
    import torch

    task = resolve_task(task_name)
    if episodes < 1:
        raise SafexError(f"--episodes must be at least 1, not {episodes}.")
    if threads < 1:
        raise SafexError(f"--threads must be at least 1, not {threads}.")
    if terminal_label not in TERMINAL_LABELS:
        raise unknown("terminal label reading", terminal_label, TERMINAL_LABELS)
    check_termination(task, termination)
    env_kwargs = env_kwargs or {}
    if env_kwargs:
        check_env_kwargs(task.env_id, env_kwargs, "--env-kwarg")
    out = Path(out) if out is not None else Path("data/demos") / f"{task.name}.h5"
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        with exclusive(out):
            refuse_existing(out, force)
            made_by = make_policy(
                policy, task, seed, demonstrator_steps, env_kwargs, threads, progress, settings
            )
            label = policy if policy in ("random", "sac") else str(Path(policy).resolve())
            recorded = record_episodes(
                task, made_by.act, episodes, out, label, seed, progress, terminal_label,
                env_kwargs, extra={**made_by.attrs, "termination": termination},
            )  # fmt: skip
    finally:
        torch.set_num_threads(before)
    if recorded == 0:
        raise Interrupted(
            f"stopped recording {out} before its first episode ended: nothing written."
        )
    if recorded < episodes:
        raise Interrupted(
            f"stopped recording {out} at {recorded} of its {episodes} episodes: the file keeps "
            "them and says so, and pretrain refuses it; the same command with --force records "
            "it again."
        )
    return out
