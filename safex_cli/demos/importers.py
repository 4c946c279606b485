"""Bring demonstrations in from Minari datasets and D4RL files, and export them to Minari.

Both importers read the source completely and check it before anything is written; the output is
built under a temporary name and renamed into place (all or nothing).
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import shutil
from pathlib import Path

import gymnasium as gym
import h5py
import numpy as np

from safex_cli.demos.store import (
    DemoWriter,
    Episode,
    check_episode,
    episode_names,
    open_hdf5,
    read_demos,
    refuse_existing,
)
from safex_cli.envs import Task, resolve_task
from safex_cli.errors import SafexError
from safex_cli.files import exclusive
from safex_cli.tasks import EPISODE_CAP


def minari_root() -> Path:
    """Where Minari keeps its datasets: ``MINARI_DATASETS_PATH`` or ``~/.minari/datasets``."""
    return Path(os.environ.get("MINARI_DATASETS_PATH", Path.home() / ".minari" / "datasets"))


def find_minari_dataset(source: str) -> Path | None:
    """The ``data`` folder of a Minari dataset given by folder path or id; None if not found."""
    path = Path(source)
    for candidate in (path / "data", path):
        if (candidate / "main_data.hdf5").is_file():
            return candidate
    root = minari_root()
    base = root / source
    if (base / "data" / "main_data.hdf5").is_file():
        return base / "data"
    if not re.search(r"-v\d+$", source) and base.parent.is_dir():  # no version: take the latest
        versions = sorted(
            (int(m.group(1)), p)
            for p in base.parent.iterdir()
            if (m := re.fullmatch(re.escape(base.name) + r"-v(\d+)", p.name))
        )
        if versions and (versions[-1][1] / "data" / "main_data.hdf5").is_file():
            return versions[-1][1] / "data"
    return None


def _minari_env_id(data_dir: Path) -> str | None:
    meta_file = data_dir / "metadata.json"
    if not meta_file.is_file():
        return None
    try:
        spec = json.loads(meta_file.read_text()).get("env_spec")
        return json.loads(spec)["id"] if isinstance(spec, str) else (spec or {}).get("id")
    except (ValueError, KeyError, TypeError):
        return None


def read_minari(data_dir: Path) -> list[Episode]:
    """Episodes of a Minari HDF5 dataset, checked."""
    main = data_dir / "main_data.hdf5"
    episodes = []
    with open_hdf5(main, "Minari dataset file") as f:
        for name in episode_names(f):
            g = f[name]
            where = f"{main}: {name}"
            for key in ("observations", "actions", "rewards", "terminations", "truncations"):
                if key not in g:
                    raise SafexError(f"{where} has no '{key}' dataset.")
                if not isinstance(g[key], h5py.Dataset):
                    raise SafexError(f"{where} stores '{key}' as a group: only Box spaces import.")
            try:
                ep = Episode(
                    observations=g["observations"][()],
                    actions=g["actions"][()],
                    rewards=g["rewards"][()].astype(np.float64),
                    terminations=g["terminations"][()].astype(bool),
                    truncations=g["truncations"][()].astype(bool),
                )
            except OSError as e:
                raise SafexError(f"{where} cannot be read (damaged file).") from e
            check_episode(ep, where)
            episodes.append(ep)
    if not episodes:
        raise SafexError(f"{main} holds no episodes.")
    return episodes


def read_d4rl(path: Path) -> list[Episode]:
    """Split a D4RL-layout file (flat arrays) into episodes where ``terminals | timeouts``.

    An episode's last observation is taken from ``next_observations`` where the file has it;
    without it, each episode's last transition is dropped (its final observation is unknown).
    Rows after the last end (an unfinished episode) are dropped.
    """
    with open_hdf5(path, "D4RL file") as f:
        missing = [
            k for k in ("observations", "actions", "rewards", "terminals", "timeouts") if k not in f
        ]
        if missing:
            raise SafexError(f"{path} has no '{missing[0]}' dataset: it is not a D4RL-layout file.")
        try:
            obs = f["observations"][()]
            act = f["actions"][()]
            rew = f["rewards"][()].astype(np.float64).reshape(-1)
            term = f["terminals"][()].astype(bool).reshape(-1)
            tout = f["timeouts"][()].astype(bool).reshape(-1)
            nxt = f["next_observations"][()] if "next_observations" in f else None
        except OSError as e:
            raise SafexError(f"{path} cannot be read (damaged file).") from e
    n = len(obs)
    lengths = {
        "actions": len(act),
        "rewards": len(rew),
        "terminals": len(term),
        "timeouts": len(tout),
    }
    if nxt is not None:
        lengths["next_observations"] = len(nxt)
    for key, m in lengths.items():
        if m != n:
            raise SafexError(f"{path} has {n} observations but {m} {key}.")
    if n == 0:
        raise SafexError(f"{path} holds no transitions.")
    ends = np.flatnonzero(term | tout)
    episodes, start = [], 0
    for end in ends:
        if nxt is not None:
            stop, observations = end + 1, np.concatenate([obs[start : end + 1], nxt[end][None]])
        else:  # the final observation is unknown: drop the last transition, keep its end flags
            stop, observations = end, obs[start : end + 1]
        ep = Episode(
            observations=observations,
            actions=act[start:stop],
            rewards=rew[start:stop],
            terminations=term[start:stop].copy(),
            truncations=(tout & ~term)[start:stop].copy(),
        )
        if nxt is None and stop > start:
            ep.terminations[-1], ep.truncations[-1] = term[end], tout[end] and not term[end]
        check_episode(ep, f"{path}: the episode starting at row {start}")
        episodes.append(ep)
        start = end + 1
    if not episodes:
        raise SafexError(f"{path} has no finished episode (no terminals or timeouts set).")
    return episodes


def import_demos(
    source: str, task_name: str | None = None, out: Path | None = None, force: bool = False
) -> Path:
    """Import a Minari dataset (id or folder) or a D4RL-layout HDF5 file as a labelled demo file."""
    data_dir = find_minari_dataset(source)
    src = Path(source)
    if data_dir is not None:
        env_id = _minari_env_id(data_dir)
        task_name = task_name or env_id
        if task_name is None:
            raise SafexError(f"{data_dir} names no environment: pass --task.")
        kind, origin = "minari", str(source)
    elif src.is_file() or src.suffix in (".h5", ".hdf5"):
        if task_name is None:
            raise SafexError(
                f"{src} is a D4RL-layout file, which names no environment: pass --task."
            )
        kind, origin = "d4rl", str(src.resolve()) if src.exists() else str(src)
    else:
        raise SafexError(
            f"Minari dataset '{source}' is not in {minari_root()}, and it is not a folder or file."
        )
    task: Task = resolve_task(task_name)
    if kind == "minari" and env_id is not None and env_id != task.env_id:
        raise SafexError(f"{data_dir} holds demonstrations of {env_id}, not {task.env_id}.")
    out = Path(out) if out is not None else Path("data/demos") / f"{task.name}.h5"
    refuse_existing(out, force)
    episodes = read_minari(data_dir) if kind == "minari" else read_d4rl(src)
    obs_dim, act_dim = episodes[0].observations.shape[1], episodes[0].actions.shape[1]
    where = data_dir if kind == "minari" else src
    if (obs_dim, act_dim) != (task.obs_dim, task.act_dim):
        raise SafexError(
            f"{where} has observations of size {obs_dim} and actions of size {act_dim}, "
            f"but {task.env_id} has {task.obs_dim} and {task.act_dim}."
        )
    for k, ep in enumerate(episodes):
        if ep.observations.shape[1] != obs_dim or ep.actions.shape[1] != act_dim:
            raise SafexError(f"{where}: episode {k} has other observation or action sizes.")
    attrs = {
        "env_id": task.env_id,
        "task": task.name,
        "source": f"{kind}:{origin}",
        "policy": kind,
        "seed": -1,
    }
    with exclusive(out), DemoWriter(out, attrs, atomic=True) as writer:
        for ep in episodes:
            writer.append(ep)
    return out


def export_demos(path: Path | str, minari_id: str, force: bool = False) -> Path:
    """Write a demonstration file as a Minari dataset that ``minari.load_dataset(id)`` reads."""
    try:
        import minari
        from minari.data_collector import EpisodeBuffer
    except ImportError as e:
        raise SafexError(
            "Export needs the minari package: install safex with the 'test' extra."
        ) from e
    demos = read_demos(path)
    target = minari_root() / minari_id
    if target.exists():
        if not force:
            raise SafexError(
                f"Minari dataset '{minari_id}' already exists at {target}: pass --force."
            )
        shutil.rmtree(target)
    buffers = [
        EpisodeBuffer(
            id=k,
            observations=ep.observations,
            actions=ep.actions,
            rewards=ep.rewards,
            terminations=ep.terminations,
            truncations=ep.truncations,
            infos={"safety": ep.safety},
        )
        for k, ep in enumerate(demos.episodes)
    ]
    spec = dataclasses.replace(gym.spec(demos.env_id), max_episode_steps=EPISODE_CAP)
    try:
        minari.create_dataset_from_buffers(
            dataset_id=minari_id,
            buffer=buffers,
            env=spec,
            eval_env=spec,  # evaluated where it was recorded
            author="safex",
            author_email="-",
            algorithm_name=f"safex:{demos.attrs.get('policy', '?')}",
            description=f"Exported by safex from {Path(path).name}.",
        )
    except Exception:
        shutil.rmtree(target, ignore_errors=True)  # nothing half-written
        raise
    return target
