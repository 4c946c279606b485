"""A run's safety model: its options checked, and its pretraining on the run's demonstrations
(``safety/model.py``'s ``pretrain``, reused where it was done already) when it names only them."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from safex_cli.config import RunConfig
from safex_cli.demos.store import (
    assumption_notes,
    read_attrs,
    refuse_success,
    terminal_reading,
)
from safex_cli.demos.whole import incomplete
from safex_cli.envs import env_kwargs_said, resolve_task
from safex_cli.errors import SafexError
from safex_cli.safety.model import load_safety_model, pretrain, too_few


def check_safety(cfg: RunConfig) -> list[str]:
    """Refuse, before any work, safety options no run can have: a model or demonstrations
    without --safety, neither with it; a model or demonstrations of another task or made with
    other environment arguments, or whose reading of the final observations contradicts
    ``shaping.terminal_label``; demonstrations whose termination means success, that are not
    whole or too few to hold out ``val_episodes``. Returns what the run should be told of the
    paper's assumptions its model's demonstrations break (``demos.store.assumption_notes``;
    pretraining says them itself)."""
    if not cfg.safety:
        if cfg.demos or cfg.safety_model:
            raise SafexError("--demos and --safety-model are for runs with --safety.")
        return []
    if cfg.safety_model:
        path = Path(cfg.safety_model)
        obs_dim = resolve_task(cfg.env_id).obs_dim
        _, saved = load_safety_model(path, cfg.env_id, obs_dim, env_kwargs=cfg.env_kwargs)
        check_model(cfg, saved)
        said = saved.get("assumptions")  # a model of an older safex keeps none
        return assumption_notes(said, cfg.shaping.form) if isinstance(said, dict) else []
    if not cfg.demos:
        raise SafexError(
            "--safety needs the demonstrations (--demos FILE) or a pretrained "
            "model (--safety-model PATH)."
        )
    attrs = read_attrs(cfg.demos)
    if attrs["env_id"] != cfg.env_id:
        raise SafexError(
            f"{cfg.demos} holds demonstrations of {attrs['env_id']}, not {cfg.env_id}."
        )
    made_in = json.loads(attrs.get("env_kwargs") or "{}")
    if made_in != cfg.env_kwargs:
        raise SafexError(
            f"{cfg.demos} holds demonstrations of {cfg.env_id} with {env_kwargs_said(made_in)}, "
            f"not with {env_kwargs_said(cfg.env_kwargs)}."
        )
    refuse_success(attrs, cfg.demos)
    for why in (incomplete(attrs, cfg.demos), _too_few(attrs, cfg)):
        if why is not None:
            raise SafexError(why)
    _check_terminal(cfg, terminal_reading(attrs, cfg.demos), cfg.demos)
    return []


def check_model(cfg: RunConfig, saved: dict) -> None:
    """Refuse the shaping settings a pretrained model (its metadata, ``saved``) cannot serve:
    a reading of the final observations other than its own, or ``shaping.clip`` without the
    range of its labels (a model of an older safex)."""
    _check_terminal(cfg, str(saved.get("safety_terminal", "zero")), cfg.safety_model)
    if cfg.shaping.clip and "label_range" not in saved:
        raise SafexError(
            f"{cfg.safety_model} keeps no range of its labels (an older safex pretrained it): "
            "pretrain it again to use shaping.clip."
        )


def _check_terminal(cfg: RunConfig, terminal: str, source: str | None) -> None:
    wanted = cfg.shaping.terminal_label
    if wanted not in ("model", terminal):
        raise SafexError(
            f"--set shaping.terminal_label={wanted} contradicts {source}, pretrained on final "
            f"observations labelled '{terminal}': label the demonstrations with "
            f"--terminal-label {wanted} and pretrain again."
        )


def _too_few(attrs: dict, cfg: RunConfig) -> str | None:
    held = attrs.get("total_episodes")
    return None if held is None else too_few(cfg.demos, int(held), cfg.val_episodes)


def prepare_safety(cfg: RunConfig, progress: bool = True) -> RunConfig:
    """Pretrain on ``demos`` (or reuse that pretraining) where a +safety run names only them;
    its options are :func:`check_safety`'s to refuse, before."""
    if not cfg.safety or cfg.safety_model:
        return cfg
    result = pretrain(
        Path(cfg.demos),
        epochs=cfg.pretrain_epochs,
        val_every=cfg.val_every,
        val_episodes=cfg.val_episodes,
        seed=0,
        batch_size=cfg.pretrain_batch_size,
        lr=cfg.pretrain_lr,
        progress=progress,
        reuse=True,
        threads=cfg.threads,
    )
    return dataclasses.replace(cfg, safety_model=str(result.model_path))
