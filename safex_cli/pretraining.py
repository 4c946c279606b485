"""A run's safety model: its options checked, and its pretraining on the run's demonstrations
(``safety/model.py``'s ``pretrain``, reused where it was done already) when it names only them."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from safex_cli.config import RunConfig
from safex_cli.demos.store import read_attrs
from safex_cli.envs import resolve_task
from safex_cli.errors import SafexError
from safex_cli.safety.model import load_safety_model, pretrain


def prepare_safety(cfg: RunConfig, progress: bool = True) -> RunConfig:
    """Check the safety options; pretrain on ``demos`` (or reuse that pretraining) if asked."""
    if not cfg.safety:
        if cfg.demos or cfg.safety_model:
            raise SafexError("--demos and --safety-model are for runs with --safety.")
        return cfg
    if cfg.safety_model:
        load_safety_model(Path(cfg.safety_model), cfg.env_id, resolve_task(cfg.env_id).obs_dim)
        return cfg
    if not cfg.demos:
        raise SafexError(
            "--safety needs the demonstrations (--demos FILE) or a pretrained "
            "model (--safety-model PATH)."
        )
    env_id = read_attrs(cfg.demos)["env_id"]
    if env_id != cfg.env_id:
        raise SafexError(f"{cfg.demos} holds demonstrations of {env_id}, not {cfg.env_id}.")
    result = pretrain(
        Path(cfg.demos),
        epochs=cfg.pretrain_epochs,
        val_every=cfg.val_every,
        seed=0,
        batch_size=cfg.pretrain_batch_size,
        lr=cfg.pretrain_lr,
        progress=progress,
        reuse=True,
        threads=cfg.threads,
    )
    return dataclasses.replace(cfg, safety_model=str(result.model_path))
