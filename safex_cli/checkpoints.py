"""Checkpoints and resuming: what a run directory keeps to continue exactly, written so that a
kill at any moment leaves one that loads, and the checks a resumed run passes first.

``checkpoint.pt`` holds the networks, optimisers, counters and every random state (read with
``weights_only=True``: no pickle); the replay buffer's transitions are in the ``buffer-*.npz``
file it names; ``checkpoint.prev.pt`` is the one before, to fall back on.
"""

from __future__ import annotations

import contextlib
import json
import os
import zipfile
from pathlib import Path

import numpy as np
import torch

from safex_cli.buffer import ReplayBuffer
from safex_cli.config import RNG_SCHEME, RunConfig, changed_settings, config_from_dict
from safex_cli.envs import env_kwargs_text
from safex_cli.errors import SafexError
from safex_cli.files import replacing, write_rows
from safex_cli.streams import Streams

PREVIOUS = "checkpoint.prev.pt"  # the checkpoint before checkpoint.pt, kept to fall back on


def save_checkpoint(
    path: Path, state: dict, buffer: ReplayBuffer | None = None, current_buffer: str | None = None
) -> str | None:
    """Write ``checkpoint.pt`` and the buffer's transitions, keeping the checkpoint before it
    (``checkpoint.prev.pt``) and its buffer file (``current_buffer``, the one the present
    ``checkpoint.pt`` names); returns the new buffer file's name.

    In this order, so that a kill at any moment leaves a checkpoint whose buffer file exists,
    and from the second checkpoint on a previous one to fall back on:

    1. the transitions go to a new ``buffer-<token>.npz``, the file the checkpoint names;
    2. the checkpoint goes to ``checkpoint.pt.tmp``, flushed and read back;
    3. the current checkpoint becomes the previous one (a hard link: ``checkpoint.pt`` itself
       is never missing);
    4. the new checkpoint is renamed onto ``checkpoint.pt``;
    5. buffer files that neither checkpoint names are removed.

    A write that fails or is interrupted removes what it had not committed, the new buffer file
    too while the checkpoint naming it is not in place.
    """
    run = path.parent
    name = f"buffer-{os.urandom(6).hex()}.npz" if buffer is not None else None
    checkpoint = None
    try:
        if buffer is not None:
            with replacing(run / name) as w:
                buffer.save_data(w.tmp)
            state = {**state, "buffer_file": name}
        with replacing(path) as checkpoint:
            torch.save(state, checkpoint.tmp)
            load_checkpoint(checkpoint.tmp)  # complete and readable, or the old one stays
            if path.exists() and not _same_file(path, run / PREVIOUS):
                with replacing(run / PREVIOUS) as previous:
                    os.link(path, previous.tmp)
    except BaseException:
        if name is not None and not (checkpoint is not None and checkpoint.committed):
            (run / name).unlink(missing_ok=True)
        raise
    for old in run.glob("buffer-*.npz"):
        if old.name not in (name, current_buffer):
            old.unlink()
    return name


def _remove_orphans(run: Path, state: dict) -> None:
    """Remove the buffer files that neither checkpoint names (a SIGKILL between a buffer file
    and the checkpoint naming it leaves one)."""
    keep = {state.get("buffer_file")}
    if (run / PREVIOUS).is_file():
        with contextlib.suppress(SafexError, AttributeError):
            keep.add(load_checkpoint(run / PREVIOUS).get("buffer_file"))
    for old in run.glob("buffer-*.npz"):
        if old.name not in keep:
            old.unlink()


def _same_file(a: Path, b: Path) -> bool:
    """Whether ``b`` is already ``a`` (a save stopped after its hard link, before its rename)."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def load_checkpoint(path: Path) -> dict:
    """Read a checkpoint with ``weights_only=True``: tensors and plain containers, never pickle."""
    if not path.is_file():
        raise SafexError(f"{path.parent} has no checkpoint to resume from.")
    try:
        return torch.load(path, weights_only=True, map_location="cpu")
    except Exception as e:
        raise SafexError(f"{path} is damaged or truncated and cannot be loaded.") from e


def load_buffer(run: Path, state: dict, buffer: ReplayBuffer) -> None:
    path = run / state.get("buffer_file", "buffer.npz")
    try:
        buffer.load_data(path)
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as e:
        raise SafexError(f"{path} is missing, damaged or truncated.") from e


def resume_point(run: Path, buffer: ReplayBuffer) -> tuple[dict, str | None]:
    """The newest checkpoint of ``run`` that loads whole, its transitions read into
    ``buffer``; and, where the newest was damaged and the previous one is used, one sentence
    saying so. The previous one then becomes ``checkpoint.pt``, so that the next checkpoint
    keeps it as its fallback instead of the damaged file."""
    path = run / "checkpoint.pt"
    try:
        state = load_checkpoint(path)
        buffer.load_state_dict(state["buffer"])
        load_buffer(run, state, buffer)
        _remove_orphans(run, state)
        return state, None
    except SafexError as newest:
        if not (run / PREVIOUS).is_file():
            raise
        damaged = newest
    try:
        state = load_checkpoint(run / PREVIOUS)
        buffer.load_state_dict(state["buffer"])
        load_buffer(run, state, buffer)
    except SafexError:
        raise damaged from None
    os.replace(run / PREVIOUS, path)
    _remove_orphans(run, state)
    note = (
        f"{str(damaged).rstrip('.')}: resuming from the checkpoint before it, at episode "
        f"{state['episode']}."
    )
    return state, note


def read_config(run: Path) -> RunConfig:
    path = run / "config.json"
    try:
        return config_from_dict(json.loads(path.read_text()))
    except FileNotFoundError:
        raise SafexError(f"{run} has no config.json: it is not a run directory.") from None
    except (ValueError, TypeError, AttributeError) as e:
        raise SafexError(f"{path} is damaged and cannot be read.") from e


# the settings `safex train` has an option of its own for (the others are --set KEY=VALUE)
OPTIONS = (
    "demos", "safety_model", "episodes_per_phase", "warmup_steps", "batch_size", "buffer_size",
    "checkpoint_every", "max_env_steps", "log_every", "threads", "device", "compile",
)  # fmt: skip


def refuse_changes(saved: RunConfig, given: RunConfig, out: Path) -> None:
    """Refuse, naming the option or setting, a value given for a resumed run that its config
    contradicts (only threads, device and checkpoint_every may change)."""
    for key, old, new in changed_settings(saved, given):
        if key == "env_kwargs":
            what, old = f"env_kwargs {env_kwargs_text(new) or '(none)'}", env_kwargs_text(old)
            old = old or "the environment's defaults"
        elif "." in key or key not in OPTIONS:
            what = f"--set {key}={new}"
        else:
            what = f"--{key.replace('_', '-')} {new}"
        raise SafexError(f"{what} contradicts the run in {out}, which has {old}.")


def refuse_older_scheme(saved: RunConfig, out: Path) -> None:
    """A run of a safex that drew everything from one generator is not resumed by this one,
    which would continue it from per-purpose streams: the run would be neither."""
    if saved.rng != RNG_SCHEME:
        raise SafexError(
            f"{out} was made by an older safex that drew all its random numbers from one "
            "generator; this one draws them per purpose and cannot resume it without mixing "
            "the two: start it again with --force."
        )


def trim_log(path: Path, episodes: int, columns: list[str]) -> None:
    """Keep the first ``episodes`` rows (those the checkpoint knows about), under this safex's
    header, ``columns`` (``files.write_rows``)."""
    # read as bytes: read_text would turn csv's \r\n into \n, and a resumed log would mix the two
    lines = path.read_bytes().decode().splitlines(keepends=True) if path.exists() else []
    write_rows(path, columns, lines[: episodes + 1])


def rng_state(env, np_rng: np.random.Generator, device: torch.device, streams: Streams) -> dict:
    state = {
        "torch": torch.get_rng_state(),
        "streams": streams.state_dict(),
        "numpy": np_rng.bit_generator.state,
        "env": env.unwrapped.np_random.bit_generator.state,
    }
    if device.type == "cuda":  # the policy's and the modules' noise is drawn on the GPU
        state["cuda"] = torch.cuda.get_rng_state(device)
    return state


def set_rng_state(
    state: dict, env, np_rng: np.random.Generator, device: torch.device, streams: Streams
) -> None:
    torch.set_rng_state(state["torch"])
    streams.load_state_dict(state["streams"])
    np_rng.bit_generator.state = state["numpy"]
    env.unwrapped.np_random.bit_generator.state = state["env"]
    if device.type == "cuda" and "cuda" in state:
        torch.cuda.set_rng_state(state["cuda"], device)
