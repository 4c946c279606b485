"""Shared helpers: run the real CLI in-process, and make small real demonstration files."""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from safex_cli import cli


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
