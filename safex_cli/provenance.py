"""What made a file: the code (safex's version and git commit), the CPU and the libraries.

One form for every artefact that numbers come from (a demonstration file's ``provenance``
attribute, JSON): two results can be compared only when their code and CPU are known, since
another commit or another CPU's instructions (AVX2, AVX-512, AMX) round differently. The CPU is
named as a person reads it (``cpu``) and as the system tells models apart (``cpu_id``: vendor,
family, model, stepping, microcode), and the machine by its boot identifier (``machine``).
"""

from __future__ import annotations

import functools
import subprocess
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

from safex_cli.machine import cpu_identity, cpu_model, machine_id, numeric_flags

LIBRARIES = ("torch", "numpy", "mujoco", "gymnasium")


@functools.lru_cache(maxsize=1)
def git_commit() -> str | None:
    """The commit of the checkout safex runs from, ``+dirty`` where ``safex_cli`` differs from it
    (a tracked file changed or a file added); None for an installed copy outside git."""
    package = Path(__file__).resolve().parent
    root = package.parent

    def git(*args: str) -> str | None:
        try:
            done = subprocess.run(
                ["git", "-C", str(root), *args], capture_output=True, text=True, timeout=30
            )
        except (OSError, subprocess.SubprocessError):
            return None
        return done.stdout.strip() if done.returncode == 0 else None

    top = git("rev-parse", "--show-toplevel")
    if top is None or Path(top).resolve() != root:
        return None
    commit = git("rev-parse", "HEAD")
    if commit is None:
        return None
    changes = git("status", "--porcelain", "--", package.name)
    return commit + ("+dirty" if changes else "")


def _version(name: str) -> str | None:
    try:
        return version(name)
    except PackageNotFoundError:
        return None


def provenance(threads: int | None = None) -> dict[str, Any]:
    """safex's version and commit, the CPU (model, identity, numeric flags, torch's CPU
    capability), the machine (its boot identifier), the torch threads (``threads``, or torch's
    present setting) and the libraries' versions."""
    import torch

    return {
        "safex": _version("safex"),
        "commit": git_commit(),
        "cpu": cpu_model(),
        "cpu_id": cpu_identity(),
        "machine": machine_id(),
        "cpu_flags": numeric_flags(),
        "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "threads": int(threads if threads is not None else torch.get_num_threads()),
        **{name: _version(name) for name in LIBRARIES},
    }


def utc_now() -> str:
    """Now, as every record of safex writes it: '2026-12-24T23:02:53Z'."""
    from datetime import datetime, timezone

    return datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def _segments(path: Path) -> list[dict[str, Any]]:
    import json

    try:
        return list(json.loads(path.read_text())["segments"])
    except (OSError, ValueError, KeyError, TypeError):
        return []  # damaged or missing: the run goes on, its provenance from here


def record_run(out: Path, threads: int, episode: int) -> None:
    """Keep what runs a run in its ``provenance.json`` (written atomically): a list of segments,
    one for each start, from the episode it starts at (0, or the checkpoint's it resumes from),
    with when it started and what ran it; :func:`record_stop` adds where and when it stopped. A
    resume on another machine, CPU or commit goes on: its pairing with its other arm weakens,
    it is not biased, and the report names it."""
    import json

    from safex_cli.files import atomic_write

    path = out / "provenance.json"
    segments = _segments(path) if episode > 0 else []
    segments.append({"from_episode": episode, "started": utc_now(), **provenance(threads)})
    atomic_write(path, json.dumps({"segments": segments}, indent=2) + "\n")


def record_stop(out: Path, episode: int) -> None:
    """The last segment's end: the episode it stopped before and when (a SIGKILL records none;
    the next segment's ``from_episode`` then says where the run went on from)."""
    import json

    from safex_cli.files import atomic_write

    path = out / "provenance.json"
    segments = _segments(path)
    if not segments:
        return
    segments[-1].update(to_episode=episode, stopped=utc_now())
    atomic_write(path, json.dumps({"segments": segments}, indent=2) + "\n")
