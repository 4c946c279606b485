"""Record demonstrations by running a policy (observation -> action) in the task's environment.

Which policy (random, a freshly trained demonstrator, a run) is decided above this module, in
``safex_cli.demonstrators``, so that demonstrations do not depend on training.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from safex_cli.demos.store import DemoWriter, Episode
from safex_cli.envs import Task, make_env
from safex_cli.interrupts import StopRequest
from safex_cli.progress import progress_bar

Policy = Callable[[np.ndarray], np.ndarray]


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


def record_episodes(
    task: Task,
    act: Policy,
    episodes: int,
    out: Path,
    policy: str = "random",
    seed: int = 0,
    progress: bool = True,
    terminal: str = "zero",
    env_kwargs: dict[str, Any] | None = None,
    extra: dict[str, Any] | None = None,
) -> int:
    """Roll out ``episodes`` of ``act`` into a labelled demonstration file at ``out``, each
    appended and flushed as it finishes. ``policy`` names the policy in the file's attributes
    and ``extra`` adds what its caller knows of it (``safex_cli.demonstrators``: the steps its
    demonstrator trained, whether it finished, its settings). ``terminal``: the reading of the
    final observations' label; ``env_kwargs``: the environment's arguments, kept in the file
    (JSON). The file also keeps the episodes asked for (``episodes_asked``: a recording stopped
    part-way leaves fewer) and what made it (``provenance``, JSON: ``safex_cli.provenance``).

    Ctrl-C or SIGTERM ends the recording after the episode it is in (a second signal at once):
    the file is put in place with the episodes it finished, or not at all before the first.
    Returns how many it holds."""
    from safex_cli.provenance import provenance

    env_kwargs = env_kwargs or {}
    env = make_env(task, seed, env_kwargs)
    attrs = {
        "env_id": task.env_id,
        "task": task.name,
        "source": "record",
        "policy": policy if policy in ("random", "sac") else str(Path(policy).resolve()),
        "seed": seed,
        "episodes_asked": episodes,
        "observation_shape": list(env.observation_space.shape),
        "action_shape": list(env.action_space.shape),
        "action_low": env.action_space.low.tolist(),
        "action_high": env.action_space.high.tolist(),
        "safety_terminal": terminal,
        "env_kwargs": json.dumps(env_kwargs, sort_keys=True),
        "provenance": json.dumps(provenance(), sort_keys=True),
        **(extra or {}),
    }
    lengths: list[int] = []
    returns: list[float] = []
    with StopRequest() as stop, DemoWriter(out, attrs) as writer, progress_bar(progress) as bar:
        job = bar.add_task(f"record {task.name}", total=episodes, stats="", unit="ep")
        for k in range(episodes):
            if stop.requested:
                break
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
    return writer.episodes
