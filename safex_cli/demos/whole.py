"""Whether a demonstration file is whole, and the command that records it again, whole: the half
of the file's story that needs a run's configuration (its demonstrator's recipe), kept apart so
that the store (``store.py``) imports none."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from safex_cli.config import changed_settings, config_from_dict, demonstrator_config
from safex_cli.demos.store import known, terminal_reading


def recording_command(attrs: dict[str, Any], path: Path | str) -> str:
    """The ``safex record-demos`` command that records the file at ``path`` again, whole."""
    words = ["safex record-demos", str(attrs.get("task", attrs["env_id"]))]
    words += ["--episodes", str(attrs.get("episodes_asked", attrs.get("total_episodes", 1)))]
    policy = str(attrs.get("policy", "random"))
    words += ["--policy", policy, "--seed", str(attrs.get("seed", 0))]
    if policy == "sac" and known(attrs, "demonstrator_steps_asked") is not None:
        words += ["--demonstrator-steps", str(attrs["demonstrator_steps_asked"])]
    settings = json.loads(attrs.get("demonstrator_settings") or "{}")
    if settings.get("threads"):
        words += ["--threads", str(settings["threads"])]
    env_kwargs = json.loads(attrs.get("env_kwargs") or "{}")
    for key, value in env_kwargs.items():
        words += ["--env-kwarg", f"{key}={json.dumps(value)}"]
    if policy == "sac" and settings and known(attrs, "demonstrator_steps_asked") is not None:
        words += _demonstrator_sets(attrs, settings, env_kwargs)
    if terminal_reading(attrs, path) != "zero":
        words += ["--terminal-label", terminal_reading(attrs, path)]
    return " ".join([*words, "--out", str(path), "--force"])


def _demonstrator_sets(attrs: dict[str, Any], settings: dict, env_kwargs: dict) -> list[str]:
    """``--set KEY=VALUE`` for each setting the demonstrator was trained with that its recipe
    (``config.demonstrator_config``) does not give by itself."""
    saved = config_from_dict(settings)
    recipe = demonstrator_config(
        saved.task, int(attrs["demonstrator_steps_asked"]), saved.seed, env_kwargs, saved.threads
    )
    words = []
    for key, _, value in changed_settings(recipe, saved):
        if key != "env_kwargs":  # given as --env-kwarg
            words += ["--set", f"{key}={value if isinstance(value, str) else json.dumps(value)}"]
    return words


def incomplete(attrs: dict[str, Any], path: Path | str) -> str | None:
    """Why a demonstration file is not whole, as a sentence naming the command that makes it
    whole; None when it is, or when it cannot say (an older safex's file, an import).

    Not whole: its demonstrator did not finish training, or its recording was stopped before
    the episodes it asked for."""
    fix = f"record it whole with '{recording_command(attrs, path)}'."
    if known(attrs, "demonstrator_finished") is not None and not bool(
        attrs["demonstrator_finished"]
    ):
        return (
            f"{path} was recorded with a demonstrator that had not finished training "
            f"({attrs.get('demonstrator_run', 'its run')}, {attrs.get('demonstrator_steps', '?')} "
            f"steps): finish that run, or {fix}"
        )
    asked, held = known(attrs, "episodes_asked"), attrs.get("total_episodes")
    if asked is not None and held is not None and int(held) < int(asked):
        return (
            f"{path} holds {int(held)} of the {int(asked)} episodes its recording asked for "
            f"(it was stopped): {fix}"
        )
    return None
