"""The HDF5 demonstration file: Minari's episode layout in one file, plus safex attributes.

Layout (docs/design.md): a group ``episode_<k>`` per episode with ``observations`` (N+1 rows),
``actions``, ``rewards``, ``terminations``, ``truncations`` (N rows) and ``infos/safety``
(N+1 rows). File attributes name the environment, spaces, source, seed and label constants.
Episodes are appended and flushed one at a time, under a temporary group name that is renamed
once complete, so a writer killed at any moment leaves a readable file of finished episodes.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from safex_cli.errors import SafexError
from safex_cli.files import exclusive, fsync, replacing, writing
from safex_cli.safety.labels import DEFAULT_EPS, TERMINAL_LABELS, default_c, safety_labels

FORMAT = "safex-demos/1"
_PARTIAL = "_partial_episode"


@dataclass
class Episode:
    """One demonstration: N transitions and the N+1 states they visit."""

    observations: np.ndarray  # (N+1, obs_dim)
    actions: np.ndarray  # (N, act_dim)
    rewards: np.ndarray  # (N,)
    terminations: np.ndarray  # (N,) bool
    truncations: np.ndarray  # (N,) bool
    safety: np.ndarray | None = None  # (N+1,), filled by labelling

    @property
    def length(self) -> int:
        return len(self.actions)

    @property
    def episode_return(self) -> float:
        return float(np.sum(self.rewards, dtype=np.float64))


@dataclass
class DemoSet:
    """A demonstration file read into memory: its attributes and its episodes."""

    path: Path
    attrs: dict[str, Any]
    episodes: list[Episode] = field(default_factory=list)

    @property
    def env_id(self) -> str:
        return str(self.attrs["env_id"])

    @property
    def obs_dim(self) -> int:
        return int(self.episodes[0].observations.shape[1])

    @property
    def act_dim(self) -> int:
        return int(self.episodes[0].actions.shape[1])


def check_episode(ep: Episode, where: str) -> None:
    """Raise :class:`SafexError` naming ``where`` if the episode's arrays are inconsistent."""
    n = len(ep.actions)
    if n == 0:
        raise SafexError(f"{where} is empty: it has no transitions.")
    if ep.observations.ndim != 2 or ep.actions.ndim != 2:
        raise SafexError(f"{where} has observations or actions that are not 2-D arrays.")
    if len(ep.observations) != n + 1:
        raise SafexError(
            f"{where} has {len(ep.observations)} observations for {n} actions (expected {n + 1})."
        )
    for name in ("rewards", "terminations", "truncations"):
        arr = getattr(ep, name)
        if arr.shape != (n,):
            raise SafexError(f"{where} has {len(arr)} {name} for {n} actions.")
    for name in ("observations", "actions", "rewards"):
        if not np.all(np.isfinite(getattr(ep, name))):
            raise SafexError(f"{where} has NaN or infinity in its {name}.")
    if ep.safety is not None and (
        ep.safety.shape != (n + 1,) or not np.all(np.isfinite(ep.safety))
    ):
        raise SafexError(f"{where} has safety labels of the wrong length or not finite.")


def refuse_existing(path: Path, force: bool) -> None:
    """Refuse to overwrite an existing output unless ``force``."""
    if path.exists() and not force:
        raise SafexError(f"{path} already exists: pass --force to replace it.")


class DemoWriter:
    """Append episodes to a demonstration file, labelled and flushed one at a time.

    The file is built under a temporary name (``<name>.partial``). With ``atomic=True`` it is
    renamed into place on a clean close and removed otherwise (imports: all or nothing). With
    ``atomic=False`` (recordings) it goes into place however the writer stops, with the
    episodes it finished, if it finished one (else a file that was there stays); and while it
    records, a whole copy is put in place after the first episode and then at most every
    ``snapshot_s`` seconds, so that even a SIGKILL, which can leave the file being written
    half-updated, leaves a readable file of the episodes up to that copy.
    """

    def __init__(
        self,
        path: Path | str,
        attrs: dict[str, Any],
        *,
        atomic: bool = False,
        snapshot_s: float = 10.0,
    ):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.atomic, self.snapshot_s = atomic, snapshot_s
        self._target = self.path.with_name(self.path.name + ".partial")
        self._target.unlink(missing_ok=True)  # what a killed writer left
        self.c = float(attrs.get("safety_c") or default_c(attrs["env_id"]))
        self.eps = float(attrs.get("safety_eps", DEFAULT_EPS))
        self.terminal = terminal_reading(attrs, self.path)
        # The default (oldest) superblock: a newer one marks the file "open for writing" and a
        # killed writer would leave it unreadable without h5clear.
        with writing(self.path, self._target):  # nothing of a file that could not start
            self._file = h5py.File(self._target, "w")
            self._file.attrs.update(
                {
                    "format": FORMAT,
                    "safety_c": self.c,
                    "safety_eps": self.eps,
                    **_clean(attrs),
                    "safety_terminal": self.terminal,
                }
            )
            self._file.attrs["total_episodes"] = 0
            self._file.attrs["total_steps"] = 0
            self._file.flush()
        self.episodes = 0
        self.steps = 0
        self._snapshot_at = -math.inf

    def append(self, ep: Episode) -> None:
        ep.safety = episode_labels(ep, self.c, self.eps, self.terminal)
        check_episode(ep, f"{self.path}: episode_{self.episodes}")
        with writing(self.path):  # a full disk: one sentence; finished episodes stay readable
            group = self._file.create_group(_PARTIAL)
            _write_episode(group, ep, self.episodes)
            self._file.move(_PARTIAL, f"episode_{self.episodes}")
            self._file.attrs["total_episodes"] = self.episodes + 1
            self._file.attrs["total_steps"] = self.steps + ep.length
            self._file.flush()
        self.episodes += 1
        self.steps += ep.length
        if not self.atomic and time.monotonic() - self._snapshot_at >= self.snapshot_s:
            self._snapshot()

    def _snapshot(self) -> None:
        """A whole copy of the flushed file, put in place (a recording's safety net)."""
        with replacing(self.path, self.path.with_name(self.path.name + ".tmp")) as w:
            shutil.copyfile(self._target, w.tmp)
        self._snapshot_at = time.monotonic()

    def close(self, ok: bool = True) -> None:
        """Close the file; put it in place if ``ok`` (an import) or if it holds an episode (a
        recording, however it stopped); else remove it (a recording then keeps its last copy,
        if any)."""
        closed = False
        try:
            with writing(self.path):
                self._file.close()
            closed = True
        except SafexError:
            if ok:
                raise
        if closed and (ok if self.atomic else self.episodes > 0):
            fsync(self._target)
            os.replace(self._target, self.path)
        else:
            self._target.unlink(missing_ok=True)

    def __enter__(self) -> DemoWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(ok=exc_type is None)


def _clean(attrs: dict[str, Any]) -> dict[str, Any]:
    """HDF5 attributes cannot hold None or dicts: drop the former, JSON-encode the latter."""
    return {
        k: (json.dumps(v) if isinstance(v, dict | list) else v)
        for k, v in attrs.items()
        if v is not None
    }


def _write_episode(group: h5py.Group, ep: Episode, index: int) -> None:
    group.attrs["id"] = index
    group.attrs["total_steps"] = ep.length
    group.create_dataset("observations", data=np.asarray(ep.observations))
    group.create_dataset("actions", data=np.asarray(ep.actions))
    group.create_dataset("rewards", data=np.asarray(ep.rewards, dtype=np.float64))
    group.create_dataset("terminations", data=np.asarray(ep.terminations, dtype=bool))
    group.create_dataset("truncations", data=np.asarray(ep.truncations, dtype=bool))
    group.create_group("infos").create_dataset("safety", data=ep.safety)


def episode_names(f: h5py.File) -> list[str]:
    """The finished episodes of a file, in order (partial groups of a killed writer are skipped)."""
    names = [k for k in f if k.startswith("episode_") and k[8:].isdigit()]
    return sorted(names, key=lambda k: int(k[8:]))


def open_hdf5(path: Path, what: str = "demonstration file") -> h5py.File:
    """``path`` opened to read, every way it can fail refused in one sentence naming it: missing,
    a directory, not HDF5, damaged or truncated. ``what``: what the file should be, for the
    sentence (every HDF5 file safex reads is opened here: its own, a Minari's, a D4RL's)."""
    if not path.exists():
        raise SafexError(f"{path} does not exist.")
    if path.is_dir():
        raise SafexError(f"{path} is a directory, not a {what}.")
    if not h5py.is_hdf5(path):
        raise SafexError(f"{path} is not an HDF5 file.")
    try:
        return h5py.File(path, "r")
    except OSError as e:
        raise SafexError(f"{path} is a damaged or truncated HDF5 file ({_reason(e)}).") from e


def _reason(e: Exception) -> str:
    return str(e).split("(")[0].strip().rstrip(".") or type(e).__name__


def iter_episodes(path: Path | str) -> Iterator[tuple[str, Episode]]:
    """Yield (name, episode) from a demonstration file, raising SafexError on any damage."""
    path = Path(path)
    with open_hdf5(path) as f:
        for name in episode_names(f):
            where = f"{path}: {name}"
            try:
                g = f[name]
                missing = [
                    k
                    for k in ("observations", "actions", "rewards", "terminations", "truncations")
                    if k not in g
                ]
                if missing:
                    raise SafexError(f"{where} has no '{missing[0]}' dataset.")
                ep = Episode(
                    observations=g["observations"][()],
                    actions=g["actions"][()],
                    rewards=g["rewards"][()],
                    terminations=g["terminations"][()].astype(bool),
                    truncations=g["truncations"][()].astype(bool),
                    safety=g["infos/safety"][()] if "infos/safety" in g else None,
                )
            except (OSError, KeyError, ValueError) as e:
                raise SafexError(f"{where} cannot be read ({_reason(e)}).") from e
            check_episode(ep, where)
            yield name, ep


def read_attrs(path: Path | str) -> dict[str, Any]:
    path = Path(path)
    with open_hdf5(path) as f:
        attrs = {k: _plain(v) for k, v in f.attrs.items()}
    if "env_id" not in attrs:
        raise SafexError(f"{path} has no env_id attribute: it is not a safex demonstration file.")
    return attrs


def _plain(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, bytes):
        return v.decode()
    return v


def read_demos(path: Path | str, *, require_labels: bool = True) -> DemoSet:
    """Read and validate a whole demonstration file.

    Raises:
        SafexError: naming the file and the first problem found.
    """
    path = Path(path)
    attrs = read_attrs(path)
    episodes = [ep for _, ep in iter_episodes(path)]
    if not episodes:
        raise SafexError(f"{path} holds no episodes.")
    dims = {(ep.observations.shape[1], ep.actions.shape[1]) for ep in episodes}
    if len(dims) > 1:
        raise SafexError(f"{path} mixes episodes with different observation or action sizes.")
    if require_labels:
        for k, ep in enumerate(episodes):
            if ep.safety is None:
                raise SafexError(f"{path}: episode_{k} has no safety labels: run 'safex label'.")
    return DemoSet(path, attrs, episodes)


def _one_of(attrs: dict[str, Any], key: str, choices: tuple, path: Path | str, says: str) -> str:
    """A file's attribute that takes one of ``choices``, the first where it has none; another
    value is refused in one sentence: "``path`` ``says`` 'value', not one of ..."."""
    value = str(attrs.get(key, choices[0]))
    if value not in choices:
        raise SafexError(f"{path} {says} '{value}', not one of {', '.join(choices)}.")
    return value


def terminal_reading(attrs: dict[str, Any], path: Path | str) -> str:
    """How a file's final observations are labelled (``safety_terminal``; files made before
    the attribute existed read ``zero``, as they were labelled)."""
    said = "labels its final observations by"
    return _one_of(attrs, "safety_terminal", TERMINAL_LABELS, path, said)


# What an episode's termination means (the attribute ``termination``): failure (a fall, as in
# Gymnasium's locomotion tasks and the paper's four), or success (a goal reached, as in
# MountainCarContinuous-v0). The labels count the steps left before an end, so the safety
# formula holds only where an end is a failure.
TERMINATIONS = ("failure", "success")


def termination_meaning(attrs: dict[str, Any], path: Path | str) -> str:
    """What a file's terminations mean (``termination``); a file without the attribute (an
    older safex's, an import) reads ``failure``, the paper's and Gymnasium's locomotion tasks'."""
    return _one_of(attrs, "termination", TERMINATIONS, path, "says its episodes terminate on")


def success_refusal(what: Path | str) -> str:
    """The sentence that refuses demonstrations whose termination means success."""
    return (
        f"{what}: its episodes terminate on success (termination=success), where the safety "
        "formula would call the goal the least safe state: safex labels, pretrains and shapes "
        "only with termination=failure."
    )


def refuse_success(attrs: dict[str, Any], path: Path | str) -> None:
    if termination_meaning(attrs, path) == "success":
        raise SafexError(success_refusal(path))


def episode_labels(ep: Episode, c: float, eps: float, terminal: str) -> np.ndarray:
    """An episode's labels under a reading of the final observation (``safety/labels.py``)."""
    return safety_labels(ep.length, c, eps, terminal, bool(ep.terminations[-1]))


def label_file(
    path: Path | str, c: float | None = None, eps: float = DEFAULT_EPS, terminal: str = "zero"
) -> DemoSet:
    """(Re)write every episode's ``infos/safety`` and the label constants, atomically.

    ``c`` defaults to the environment's episode cap (:func:`default_c`); ``terminal`` is the
    reading of the final observation, ``zero`` or ``formula``.

    The file is validated first; labels are written into a copy that replaces the original, so an
    interrupted labelling leaves the old file untouched. Labelling twice gives the same bytes.
    """
    if (c is not None and c <= 0) or eps <= 0:
        raise SafexError("--c and --eps must be positive.")
    if terminal not in TERMINAL_LABELS:
        from safex_cli.errors import unknown

        raise unknown("terminal label reading", terminal, TERMINAL_LABELS)
    path = Path(path)
    demos = read_demos(path, require_labels=False)
    refuse_success(demos.attrs, path)
    c = default_c(demos.env_id) if c is None else c
    tmp = path.with_name(path.name + ".labelling")
    with exclusive(path), writing(path, tmp):
        _relabel(path, tmp, demos, c, eps, terminal)
    demos.attrs.update(safety_c=float(c), safety_eps=float(eps), safety_terminal=terminal)
    return demos


def _relabel(path: Path, tmp: Path, demos: DemoSet, c: float, eps: float, terminal: str) -> None:
    tmp.write_bytes(path.read_bytes())
    try:
        with h5py.File(tmp, "r+") as f:
            for name, ep in zip(episode_names(f), demos.episodes, strict=True):
                ep.safety = episode_labels(ep, c, eps, terminal)
                infos = f[name].require_group("infos")
                if "safety" in infos and infos["safety"].shape == ep.safety.shape:
                    infos["safety"][...] = ep.safety
                else:
                    if "safety" in infos:
                        del infos["safety"]
                    infos.create_dataset("safety", data=ep.safety)
            f.attrs["safety_c"] = float(c)
            f.attrs["safety_eps"] = float(eps)
            if f.attrs.get("safety_terminal") != terminal:  # a string rewritten moves in the
                f.attrs["safety_terminal"] = terminal  # file: labelling twice keeps its bytes
        fsync(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def summarize(demos: DemoSet) -> dict[str, Any]:
    """The figures ``safex demos show`` prints."""
    lengths = np.array([ep.length for ep in demos.episodes])
    returns = np.array([ep.episode_return for ep in demos.episodes])
    labels = np.concatenate([ep.safety for ep in demos.episodes if ep.safety is not None])
    return {
        "file": str(demos.path),
        "env_id": demos.env_id,
        "source": demos.attrs.get("source", "?"),
        "policy": demos.attrs.get("policy", "?"),
        "seed": demos.attrs.get("seed", "?"),
        "episodes": len(demos.episodes),
        "steps": int(lengths.sum()),
        "obs_dim": demos.obs_dim,
        "act_dim": demos.act_dim,
        "length": (int(lengths.min()), float(lengths.mean()), int(lengths.max())),
        "return": (float(returns.min()), float(returns.mean()), float(returns.max())),
        "terminated": int(sum(bool(ep.terminations[-1]) for ep in demos.episodes)),
        "truncated": int(
            sum(bool(ep.truncations[-1]) and not ep.terminations[-1] for ep in demos.episodes)
        ),
        "rewards_negative": bool(
            np.concatenate([np.asarray(ep.rewards) for ep in demos.episodes]).mean() < 0
        ),
        "labels": (float(labels.min()), float(labels.max())) if len(labels) else (0.0, 0.0),
        "safety_c": demos.attrs.get("safety_c"),
        "safety_eps": demos.attrs.get("safety_eps"),
        "safety_terminal": terminal_reading(demos.attrs, demos.path),
        "termination": termination_meaning(demos.attrs, demos.path),
        **made_by(demos.attrs, len(demos.episodes)),
    }


def made_by(attrs: dict[str, Any], episodes: int) -> dict[str, str]:
    """What ``safex demos show`` says made a file: its demonstrator (the steps it trained
    against those asked, whether it finished, its settings), the episodes asked for against
    those held, and the code and CPU that recorded it; 'unknown' where the file cannot say
    (one of an older safex)."""

    def say(key: str) -> str:
        value = known(attrs, key)
        return "unknown" if value is None else str(value)

    out: dict[str, str] = {}
    if attrs.get("policy") not in (None, "random") or "demonstrator_steps" in attrs:
        finished = known(attrs, "demonstrator_finished")
        trained = say("demonstrator_steps") if "provenance" in attrs else "unknown"
        asked = known(attrs, "demonstrator_steps_asked")
        if asked is None and "provenance" not in attrs:  # an older safex kept the request
            asked = known(attrs, "demonstrator_steps")
        out["demonstrator"] = (
            f"{trained} steps trained"
            + (f" of {asked} asked" if asked is not None else "")
            + (", " + ("finished" if bool(finished) else "NOT finished") if finished is not None
               else ", finished: unknown")
            + f"; run {say('demonstrator_run')}"
        )  # fmt: skip
        settings = json.loads(attrs.get("demonstrator_settings") or "{}")
        if settings:
            out["demonstrator settings"] = ", ".join(
                f"{k}={settings[k]}" for k in ("profile", "seed", "threads", "device", "impl")
                if k in settings
            )  # fmt: skip
    asked = known(attrs, "episodes_asked")
    out["recorded"] = (
        f"{episodes} of {asked} episodes asked" if asked is not None
        else f"{episodes} episodes (asked: unknown)"
    )  # fmt: skip
    prov = json.loads(attrs.get("provenance") or "null")
    out["made by"] = (
        f"safex {prov.get('safex')} at {prov.get('commit') or 'no git commit'}, {prov.get('cpu')}"
        f" (torch {prov.get('torch_cpu_capability')}, {prov.get('threads')} threads), torch "
        f"{prov.get('torch')}, numpy {prov.get('numpy')}, mujoco {prov.get('mujoco')}, "
        f"gymnasium {prov.get('gymnasium')}"
        if prov else "unknown"
    )  # fmt: skip
    return out


def known(attrs: dict[str, Any], key: str) -> Any:
    """An attribute's value, or None where the file (an older safex's, an import) cannot say."""
    value = attrs.get(key)
    return None if value is None or value == "" else value


ASSUMED = ("file", "episodes", "terminated", "rewards_negative", "termination")  # of a summary


def assumption_notes(summary: dict, form: str = "paper") -> list[str]:
    """What the paper's method assumes of a task that these demonstrations break, one sentence
    each: that episodes end by falling (the labels measure the steps left before an end; where
    no episode ends before its time limit they measure time alone, and where an end is a
    success the formula calls the goal the least safe state), and that rewards are positive
    (the paper's ``r * (1 + alpha * safety)`` then raises the reward of safe states; with
    negative rewards it lowers it, which the sign-aware ``form`` does not). ``summary``: a
    :func:`summarize`'s, or its ``ASSUMED`` keys (what a model file keeps of them)."""
    notes = []
    if summary.get("termination") == "success":
        notes.append(success_refusal(summary["file"]))
    if summary["terminated"] == 0:
        notes.append(
            f"{summary['file']}: none of its {summary['episodes']} episodes terminated (all "
            "reached the time limit), so its safety labels measure only the time left before "
            "the limit, not the danger of a state."
        )
    if summary.get("rewards_negative") and form == "paper":
        notes.append(
            f"{summary['file']}: its rewards are negative on average, so the paper's transform "
            "r * (1 + alpha * safety) lowers the reward of the states the model calls safe "
            "(--set shaping.form=sign_aware raises it instead)."
        )
    return notes
