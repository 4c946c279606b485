"""Task names -> Gymnasium ids, environment construction with the 500-step cap, spaces."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from safex_cli.errors import SafexError, did_you_mean
from safex_cli.tasks import TASKS, episode_cap


@dataclass(frozen=True)
class Task:
    """A resolved task: its short name (or the Gymnasium id itself) and its Gymnasium id."""

    name: str
    env_id: str
    obs_dim: int
    act_dim: int


def resolve_task(name: str) -> Task:
    """Map a task name (``hopper``...) or any Gymnasium id with Box spaces to a :class:`Task`.

    Raises:
        SafexError: if the name is neither a known task nor a registered Box-space Gymnasium id.
    """
    spec = TASKS.get(name.lower())
    env_id = spec.env_id if spec is not None else name
    if env_id not in gym.registry:
        hint = did_you_mean(name, [*TASKS, *gym.registry])
        raise SafexError(
            f"Unknown task '{name}'{hint}: use one of {', '.join(TASKS)}, or a registered "
            "Gymnasium id."
        )
    env = gym.make(env_id)
    try:
        obs_space, act_space = env.observation_space, env.action_space
    finally:
        env.close()
    if not isinstance(obs_space, gym.spaces.Box) or not isinstance(act_space, gym.spaces.Box):
        raise SafexError(f"Task '{name}' ({env_id}) needs Box observation and action spaces.")
    short = next((k for k, v in TASKS.items() if v.env_id == env_id), env_id)
    return Task(short, env_id, int(np.prod(obs_space.shape)), int(np.prod(act_space.shape)))


def make_env(
    task: Task | str, seed: int | None = None, env_kwargs: dict[str, Any] | None = None
) -> gym.Env:
    """Make the task's environment with its step cap and ``env_kwargs`` (keyword arguments of
    ``gym.make``, checked by :func:`check_env_kwargs`); seed its action space if asked."""
    env_id = task.env_id if isinstance(task, Task) else resolve_task(task).env_id
    env = gym.make(env_id, max_episode_steps=episode_cap(env_id), **(env_kwargs or {}))
    if seed is not None:
        env.action_space.seed(seed)
    return env


def env_kwargs_text(env_kwargs: dict[str, Any]) -> str:
    """``healthy_reward=0,ctrl_cost_weight=0.01``: how files, folders and reports name them."""
    import json

    return ",".join(f"{k}={json.dumps(v)}" for k, v in sorted(env_kwargs.items()))


def env_kwargs_said(env_kwargs: dict[str, Any]) -> str:
    """The environment's arguments as a sentence names them: their text, or "its default
    arguments" where there are none."""
    return env_kwargs_text(env_kwargs) or "its default arguments"


def check_env_kwargs(env_id: str, env_kwargs: dict[str, Any], source: str = "--set") -> None:
    """Refuse, in one sentence, an argument the environment's constructor does not take, or the
    step cap (each task's, fixed: episode_cap)."""
    import inspect

    if "max_episode_steps" in env_kwargs:
        raise SafexError(
            f"env_kwargs.max_episode_steps ({source}) is not an environment argument: the step "
            f"cap of {env_id} is fixed ({episode_cap(env_id)})."
        )
    entry = gym.spec(env_id).entry_point
    creator = gym.envs.registration.load_env_creator(entry) if isinstance(entry, str) else entry
    known: list[str] = []
    # a constructor that passes **kwargs on takes its base class's arguments too
    for cls in inspect.getmro(creator) if inspect.isclass(creator) else [creator]:
        init = cls.__init__ if inspect.isclass(cls) else cls
        params = inspect.signature(init).parameters.values()
        known += [p.name for p in params if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]
        if not any(p.kind is p.VAR_KEYWORD for p in params):
            break
    known = list(dict.fromkeys(k for k in known if k not in ("self", "render_mode")))
    for name in env_kwargs:
        if name not in known:
            raise SafexError(
                f"{env_id} takes no argument '{name}' (env_kwargs.{name}, {source})"
                f"{did_you_mean(name, known)}; it takes {', '.join(known)}."
            )


def random_transitions(env: gym.Env, steps: int, seed: int = 0):
    """``steps`` transitions of the uniform random policy, as ``(obs, action, reward, next_obs,
    terminated, episode_ended)``; a new episode starts after each end (for benches and tests)."""
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    for _ in range(steps):
        action = env.action_space.sample()
        next_obs, reward, terminated, truncated, _ = env.step(action)
        yield obs, action, float(reward), next_obs, terminated, terminated or truncated
        obs = env.reset()[0] if terminated or truncated else next_obs
