"""Record demonstrations by running a policy in the task's environment.

Policies come from a small registry: ``random`` (uniform actions), ``sac`` (a SAC demonstrator
trained on the spot for ``demonstrator_steps``) or the path of a training run or checkpoint.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from safex_cli.demos.store import DemoWriter, Episode, refuse_existing
from safex_cli.envs import Task, make_env, resolve_task
from safex_cli.errors import SafexError
from safex_cli.files import exclusive
from safex_cli.progress import progress_bar

Policy = Callable[[np.ndarray], np.ndarray]


def make_policy(name: str, task: Task, seed: int, demonstrator_steps: int = 20_000) -> Policy:
    """Look a policy up in the registry: ``random``, ``sac``, or a run directory / checkpoint."""
    if name == "random":
        space = make_env(task).action_space
        space.seed(seed)
        return lambda obs: space.sample()
    if name == "sac":
        from safex_cli.train import train_demonstrator

        return train_demonstrator(task.name, demonstrator_steps, seed)
    path = Path(name)
    if path.exists():
        from safex_cli.train import load_policy

        return load_policy(path, task.env_id)
    raise SafexError(
        f"Unknown policy '{name}': use random, sac, or the path of a run directory or checkpoint."
    )


def run_episode(env, policy: Policy, seed: int | None = None) -> Episode:
    """Roll out one episode of ``policy`` (the env's step cap ends it at the latest)."""
    obs, _ = env.reset(seed=seed)
    observations, actions, rewards, terms, truncs = [obs], [], [], [], []
    while True:
        action = np.asarray(policy(obs), dtype=np.float32)
        obs, reward, terminated, truncated, _ = env.step(action)
        observations.append(obs)
        actions.append(action)
        rewards.append(reward)
        terms.append(terminated)
        truncs.append(truncated)
        if terminated or truncated:
            break
    return Episode(
        observations=np.asarray(observations, dtype=np.float64),
        actions=np.asarray(actions, dtype=np.float32),
        rewards=np.asarray(rewards, dtype=np.float64),
        terminations=np.asarray(terms, dtype=bool),
        truncations=np.asarray(truncs, dtype=bool),
    )


def record_demos(
    task_name: str,
    episodes: int = 100,
    policy: str = "random",
    seed: int = 0,
    out: Path | None = None,
    force: bool = False,
    demonstrator_steps: int = 20_000,
    progress: bool = True,
) -> Path:
    """Record ``episodes`` demonstrations of ``policy`` on a task into a labelled HDF5 file.

    Episodes are appended and flushed as they finish, so an interrupted recording keeps them.
    Returns the path written (default ``data/demos/<task>.h5``).
    """
    task = resolve_task(task_name)
    if episodes < 1:
        raise SafexError(f"--episodes must be at least 1, not {episodes}.")
    out = Path(out) if out is not None else Path("data/demos") / f"{task.name}.h5"
    with exclusive(out):
        refuse_existing(out, force)
        act = make_policy(policy, task, seed, demonstrator_steps)
        _record(task, episodes, policy, seed, out, demonstrator_steps, act, progress)
    return out


def _record(task, episodes, policy, seed, out, demonstrator_steps, act, progress) -> None:
    env = make_env(task, seed)
    attrs = {
        "env_id": task.env_id,
        "task": task.name,
        "source": "record",
        "policy": policy if policy in ("random", "sac") else str(Path(policy).resolve()),
        "demonstrator_steps": demonstrator_steps if policy == "sac" else None,
        "seed": seed,
        "observation_shape": list(env.observation_space.shape),
        "action_shape": list(env.action_space.shape),
        "action_low": env.action_space.low.tolist(),
        "action_high": env.action_space.high.tolist(),
    }
    lengths: list[int] = []
    returns: list[float] = []
    with DemoWriter(out, attrs) as writer, progress_bar(progress) as bar:
        job = bar.add_task(f"record {task.name}", total=episodes, stats="")
        for k in range(episodes):
            ep = run_episode(env, act, seed=seed if k == 0 else None)
            writer.append(ep)
            lengths.append(ep.length)
            returns.append(ep.episode_return)
            bar.update(
                job,
                advance=1,
                stats=f"len {np.mean(lengths):.0f}  return {np.mean(returns):.1f}",
            )
    env.close()
