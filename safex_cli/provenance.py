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
