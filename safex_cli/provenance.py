"""What made a file: the code (safex's version and git commit), the CPU and the libraries.

One form for every artefact that numbers come from (a demonstration file's ``provenance``
attribute, JSON): two results can be compared only when their code and CPU are known, since
another commit or another CPU's instructions (AVX2, AVX-512, AMX) round differently.
"""

from __future__ import annotations

import functools
import subprocess
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

from safex_cli.machine import cpu_model, numeric_flags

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
    """safex's version and commit, the CPU (model, numeric flags, torch's CPU capability), the
    torch threads (``threads``, or torch's present setting) and the libraries' versions."""
    import torch

    return {
        "safex": _version("safex"),
        "commit": git_commit(),
        "cpu": cpu_model(),
        "cpu_flags": numeric_flags(),
        "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "threads": int(threads if threads is not None else torch.get_num_threads()),
        **{name: _version(name) for name in LIBRARIES},
    }


def record_run(out: Path, threads: int, episode: int) -> None:
    """Keep what runs a run in its ``provenance.json`` (written atomically): a list of segments,
    the first at its start; a resumed run adds one, from the episode it resumes at, when any of
    the code, CPU, threads or libraries differ from the last (a run resumed on another CPU goes
    on: its pairing with its other arm weakens, it is not biased)."""
    import json
    from datetime import datetime, timezone

    from safex_cli.files import atomic_write

    path = out / "provenance.json"
    segments: list[dict[str, Any]] = []
    if episode > 0 and path.is_file():
        try:
            segments = list(json.loads(path.read_text())["segments"])
        except (ValueError, KeyError, TypeError):
            segments = []  # damaged: the run goes on, its provenance from here
    now = provenance(threads)
    if segments and {k: segments[-1].get(k) for k in now} == now:
        return
    started = datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    segments.append({"from_episode": episode, "started": started, **now})
    atomic_write(path, json.dumps({"segments": segments}, indent=2) + "\n")
