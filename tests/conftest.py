"""Shared helpers: run the real CLI in-process, and make small real demonstration files.

`make test` runs the suite two tests at a time (pytest-xdist, ``-n auto``: one worker per core),
each worker and every process it starts on one torch thread (SAFEX_THREADS=1, set here before
safex is imported: two processes of 2 threads on 2 cores run far slower than twice one), and with
a speed cache of its own (SAFEX_CACHE), never the user's. Tests that start Ray share the group
"ray" (``--dist loadgroup``: one worker runs them in turn), since one of them kills a Ray worker it
finds among the machine's processes. The slow learning checks start first, so that they do not
finish alone at the end.
"""

from __future__ import annotations

import os
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import pytest

if os.environ.get("PYTEST_XDIST_WORKER"):
    os.environ.setdefault("SAFEX_THREADS", "1")
# the speeds runs remember for their price lines (price.py): this session's own, in a scratch
# folder, never the user's cache
os.environ["SAFEX_CACHE"] = tempfile.mkdtemp(prefix="safex-cache-")

from safex_cli import cli  # after SAFEX_THREADS: the configuration reads it once, at import


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The slow learning checks first (the sort is stable: the rest keep their order)."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)


@dataclass
class Result:
    code: int
    out: str
    err: str


@pytest.fixture
def safex(capsys, monkeypatch, tmp_path):
    """Call ``safex ARGS...`` as a user would (in-process, cwd = a fresh tmp dir)."""
    monkeypatch.chdir(tmp_path)

    def run(*args: str) -> Result:
        monkeypatch.setattr(sys, "argv", ["safex", *map(str, args)])
        code = 0
        try:
            cli.main()
        except SystemExit as e:
            code = int(e.code or 0)
        captured = capsys.readouterr()
        return Result(code, captured.out, captured.err)

    return run


def one_sentence_error(r: Result, *fragments: str) -> None:
    """Exit 2, no traceback, one sentence on stderr that names what it should."""
    assert r.code == 2, (r.code, r.out, r.err)
    assert "Traceback" not in r.err + r.out
    text = " ".join(r.err.split())
    assert text.startswith("error:"), text
    for frag in fragments:
        assert frag in text, (frag, text)


@pytest.fixture(scope="session")
def hopper_demos(tmp_path_factory) -> Path:
    """Twelve random Hopper-v5 demonstrations, recorded once per test session."""
    from safex_cli.demonstrators import record_demos

    path = tmp_path_factory.mktemp("demos") / "hopper.h5"
    return record_demos("hopper", episodes=12, seed=3, out=path, progress=False)
