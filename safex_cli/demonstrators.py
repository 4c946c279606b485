"""Demonstrators: the policies demonstrations are recorded with, and recording with them.

This sits above ``demos`` and ``train``: a demonstration file knows nothing of training, and a
demonstrator is a training run. ``random`` is uniform actions; ``sac`` a SAC agent trained on the
spot for ``demonstrator_steps`` (the paper's non-optimal demonstrator, reused once trained); a
path, the policy of that run directory or checkpoint.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

from safex_cli.config import make_config, unknown
from safex_cli.demos.record import Policy, record_episodes
from safex_cli.demos.store import refuse_existing
from safex_cli.envs import Task, check_env_kwargs, env_kwargs_text, make_env, resolve_task
from safex_cli.errors import SafexError
from safex_cli.files import exclusive
from safex_cli.safety.labels import TERMINAL_LABELS
from safex_cli.train import load_policy, train


def make_policy(
    name: str,
    task: Task,
    seed: int,
    demonstrator_steps: int = 20_000,
    env_kwargs: dict[str, Any] | None = None,
) -> Policy:
    """Look a policy up: ``random``, ``sac``, or a run directory / checkpoint."""
    if name == "random":
        space = make_env(task, env_kwargs=env_kwargs).action_space
        space.seed(seed)
        return lambda obs: space.sample()
    if name == "sac":
        return train_demonstrator(task.name, demonstrator_steps, seed, env_kwargs=env_kwargs)
    path = Path(name)
    if path.exists():
        return load_policy(path, task.env_id, env_kwargs=env_kwargs or {})
    raise SafexError(
        f"Unknown policy '{name}': use random, sac, or the path of a run directory or checkpoint."
    )


def train_demonstrator(
    task: str,
    steps: int,
    seed: int,
    root: Path = Path("data/demonstrators"),
    progress: bool = True,
    env_kwargs: dict[str, Any] | None = None,
):
    """Train SAC for ``steps`` environment steps (reused if already trained in the same
    environment) and return its stochastic policy: the paper's non-optimal demonstrator."""
    t = resolve_task(task)
    env_kwargs = env_kwargs or {}
    name = f"{t.name}-sac-{steps}-seed-{seed}"
    if env_kwargs:  # another environment: another demonstrator
        name += "-" + hashlib.sha256(env_kwargs_text(env_kwargs).encode()).hexdigest()[:10]
    out = root / name
    if not (out / "done").exists():
        cfg = make_config(
            t.name,
            "sac",
            seed=seed,
            profile="paper",
            settings={f"env_kwargs.{k}": v for k, v in env_kwargs.items()},
            max_env_steps=steps,
            warmup_steps=min(5000, steps // 5),
            compile=False,
        )
        train(cfg, out, resume=(out / "checkpoint.pt").exists(), force=False, progress=progress)
    return load_policy(out, t.env_id)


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
) -> Path:
    """``safex record-demos``: ``episodes`` demonstrations of ``policy`` on a task, in a labelled
    HDF5 file (default ``data/demos/<task>.h5``); returns its path.

    The output is locked and checked before a demonstrator is trained, so a busy or existing
    file is refused at once. Episodes are flushed as they finish: an interrupted recording
    keeps them.
    """
    task = resolve_task(task_name)
    if episodes < 1:
        raise SafexError(f"--episodes must be at least 1, not {episodes}.")
    if terminal_label not in TERMINAL_LABELS:
        raise unknown("terminal label reading", terminal_label, TERMINAL_LABELS)
    env_kwargs = env_kwargs or {}
    if env_kwargs:
        check_env_kwargs(task.env_id, env_kwargs, "--env-kwarg")
    out = Path(out) if out is not None else Path("data/demos") / f"{task.name}.h5"
    with exclusive(out):
        refuse_existing(out, force)
        act = make_policy(policy, task, seed, demonstrator_steps, env_kwargs)
        label = policy if policy in ("random", "sac") else str(Path(policy).resolve())
        steps = demonstrator_steps if policy == "sac" else None
        record_episodes(
            task, act, episodes, out, label, seed, steps, progress, terminal_label, env_kwargs
        )
    return out
