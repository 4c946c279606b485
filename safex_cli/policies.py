"""Trained policies: a run's agent loaded from its checkpoint, as a policy for recording
demonstrations, and evaluated."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from safex_cli.agents.sac import SAC
from safex_cli.backends import pick
from safex_cli.checkpoints import load_checkpoint, read_config
from safex_cli.config import RunConfig
from safex_cli.envs import env_kwargs_said, make_env
from safex_cli.errors import SafexError


def load_agent(path: Path) -> tuple[SAC, RunConfig]:
    """The agent of a run directory (or of its ``checkpoint.pt``), with the run's config."""
    path = Path(path)
    run = path.parent if path.is_file() else path
    cfg = read_config(run)
    state = load_checkpoint(run / "checkpoint.pt" if path.is_dir() else path)
    env = make_env(cfg.env_id, env_kwargs=cfg.env_kwargs)
    agent = pick(SAC, cfg.impl)(  # as the run trained it
        env.observation_space.shape[0],
        env.action_space.shape[0],
        env.action_space.low,
        env.action_space.high,
        cfg.sac,
    )
    env.close()
    try:
        agent.load_state_dict(state["agent"])
    except (KeyError, RuntimeError) as e:
        raise SafexError(f"{path} does not hold a SAC agent that matches its config.json.") from e
    return agent, cfg


def load_policy(
    path: Path,
    env_id: str | None = None,
    deterministic: bool = False,
    env_kwargs: dict[str, Any] | None = None,
):
    """A policy (observation -> action) from a run directory or checkpoint; with ``env_id``,
    refused unless it is the run's environment, and with ``env_kwargs`` too, unless that
    environment so made has the observations and actions the policy was trained on."""
    agent, cfg = load_agent(path)
    if env_id is not None and cfg.env_id != env_id:
        raise SafexError(f"{path} holds a policy for {cfg.env_id}, not {env_id}.")
    if env_id is not None and env_kwargs is not None:
        env = make_env(env_id, env_kwargs=env_kwargs)
        shapes = env.observation_space.shape[0], env.action_space.shape[0]
        env.close()
        if shapes != (agent.obs_dim, agent.act_dim):
            made, wanted = (env_kwargs_said(k) for k in (cfg.env_kwargs, env_kwargs))
            raise SafexError(
                f"{path} holds a policy of {agent.obs_dim} observations and {agent.act_dim} "
                f"actions ({env_id} with {made}), but {env_id} with {wanted} has {shapes[0]} "
                f"and {shapes[1]}: record with the arguments it was trained with."
            )
    return lambda obs: agent.act(obs, deterministic=deterministic)


def evaluate(policy, env_id: str, episodes: int = 5, seed: int = 10_000) -> float:
    """Mean return of ``policy`` over ``episodes`` episodes (seeded, capped like training)."""
    env = make_env(env_id)
    returns = []
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        total, done = 0.0, False
        while not done:
            obs, r, term, trunc, _ = env.step(policy(obs))
            total += float(r)
            done = term or trunc
        returns.append(total)
    env.close()
    return float(np.mean(returns))
