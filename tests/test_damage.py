"""Every file a run leaves, damaged every way, met by every command that reads runs: one sentence
naming the file, exit 2 and nothing written to the output, or the documented default said once.

The matrix is generated from one table of damages (a file of a run folder or a grid folder, and
what is done to it) and one table of readers (a command line as a user enters it): a new reader
or file is one line. Each case is a real folder of real files (2 seeds, both arms, 10 episodes a
run); the readers run in-process, one case per reader in a real process."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pandas as pd
import pytest

from tests.conftest import one_sentence_error
from tests.test_report import _fake_run

RUN = Path("hopper") / "sac" / "seed-1"  # the run each damage is done to
SAFE_RUN = Path("hopper") / "sac+safety" / "seed-1"  # ... or, for its shaping, its twin


def _lines(path: Path) -> list[str]:
    return path.read_text().splitlines()


def _edit_log(column: str, value: str) -> Callable[[Path], None]:
    def edit(path: Path) -> None:
        log = pd.read_csv(path, dtype=str)
        log.loc[3, column] = value
        log.to_csv(path, index=False)

    return edit


def _config(change: Callable[[dict], None]) -> Callable[[Path], None]:
    def edit(path: Path) -> None:
        cfg = json.loads(path.read_text())
        change(cfg)
        path.write_text(json.dumps(cfg))

    return edit


def _older(cfg: dict) -> None:  # a config.json from before warmup_steps was recorded
    del cfg["warmup_steps"]
    cfg["profile"] = "medium"


# (name, file relative to the grid folder, the damage, what the readers must say or None: the
# documented default, read and said once)
DAMAGES = [
    ("log missing", RUN / "episodes.csv", lambda p: p.unlink(), "episodes.csv is missing"),
    ("log 0 bytes", RUN / "episodes.csv", lambda p: p.write_text(""), "is empty (0 bytes)"),
    ("log header only", RUN / "episodes.csv", lambda p: p.write_text(_lines(p)[0] + "\n"),
     "has no episodes"),
    ("log cut mid-row", RUN / "episodes.csv",
     lambda p: p.write_text("\n".join(_lines(p)[:4]) + "\n" + _lines(p)[4][:5]),
     "episodes.csv is damaged"),
    ("NaN length", RUN / "episodes.csv", _edit_log("length", "nan"), "length in row 4"),
    ("infinite return", RUN / "episodes.csv", _edit_log("return", "inf"), "return in row 4"),
    ("length of a wrong type", RUN / "episodes.csv", _edit_log("length", "long"),
     "length in row 4"),
    ("a missing column", RUN / "episodes.csv",
     lambda p: pd.read_csv(p).drop(columns="length").to_csv(p, index=False),
     "has no column length"),
    ("an unknown phase", RUN / "episodes.csv", _edit_log("phase", "warmup"),
     "phase is not explore or task"),
    ("config 0 bytes", RUN / "config.json", lambda p: p.write_text(""), "config.json is damaged"),
    ("config cut", RUN / "config.json", lambda p: p.write_text(p.read_text()[:20]),
     "config.json is damaged"),
    ("seed of a wrong type", RUN / "config.json", _config(lambda c: c.update(seed="one")),
     "its seed is 'one', not a int"),
    ("task missing", RUN / "config.json", _config(lambda c: c.pop("task")),
     "its task is missing"),
    ("shaping of a wrong type", SAFE_RUN / "config.json",
     _config(lambda c: c.update(shaping="paper")), "its shaping is 'paper', not a table"),
    ("an unknown shaping form", SAFE_RUN / "config.json",
     _config(lambda c: c.update(shaping={"form": "cubic"})), "its shaping.form is 'cubic'"),
    ("provenance cut", RUN / "provenance.json", lambda p: p.write_text('{"segm'),
     "provenance.json is damaged"),
    ("scalars 0 bytes", RUN / "scalars.csv", lambda p: p.write_text(""), "scalars.csv is damaged"),
    ("scalars of a wrong type", RUN / "scalars.csv",
     lambda p: p.write_text("step,losses/critic\n1000,high\n"), "scalars.csv is damaged"),
    ("rule cut", Path("rule.json"), lambda p: p.write_text('{"looks": [2'), "rule.json"),
    ("a rule's unknown metric", Path("rule.json"),
     lambda p: p.write_text(json.dumps({**json.loads(p.read_text()), "metric": "return"})),
     "rule.json holds a rule that cannot work: a stopping rule decides on exp_length or"),
    ("an older config", RUN / "config.json", _config(_older), None),
]

# (name, the command line after `safex` given the grid folder and an output folder, the files
# it never opens: a grid's rule.json is the report's, not a comparison's of two arm folders)
READERS = [
    ("report", lambda g, o: ["report", g, "--out", o, "--no-figures"], set()),
    ("report, no rule", lambda g, o: ["report", g, "--out", o, "--no-figures"], {"rule.json"}),
    (
        "compare",
        lambda g, o: ["compare", g / "hopper" / "sac", g / "hopper" / "sac+safety", "--out", o,
                      "--looks", "2", "--no-figures", "--scalar", "losses/critic"],
        {"rule.json"},
    ),
    # a grid prices a round from its plain runs' lengths and plans it from the finished runs
    ("grid --dry-run", lambda g, o: ["grid", "--config", _grid_file(g), "--dry-run"], set()),
    # the damaged grid as the published runs an undamaged one's exploration phases play again
    (
        "report --replays",
        lambda g, o: ["report", make_grid(g.parent / "replaying"), "--out", o, "--no-figures",
                      "--replays", g],
        {"rule.json"},
    ),
]


def _grid_file(grid: Path) -> Path:
    """A grid file whose experiment folder is ``grid`` (under the test's results/)."""
    path = grid.parent / "grid.toml"
    path.write_text(
        f'tasks = ["hopper"]\nalgos = ["sac"]\nprofile = "smoke"\nexperiment = "{grid.name}"\n'
        f'results = "{grid.parent}"\nlooks = [2]\nmargin_pct = 10.0\n'
    )
    return path


def make_grid(root: Path, rule: bool = True) -> Path:
    """2 seeds of plain and +safety SAC on Hopper, 10 exploration episodes each, with
    provenance and scalars, and (``rule``) the rule of a grid in rounds."""
    for seed in (0, 1):
        for safety in (False, True):
            lengths = [10 + 3 * k + seed + 4 * safety for k in range(10)]
            _fake_run(root, "sac", safety, seed, lengths, [30], [1.0], rng="streams")
            run = root / "hopper" / ("sac+safety" if safety else "sac") / f"seed-{seed}"
            seg = {"from_episode": 0, "started": "2026-12-24T00:00:00Z", "commit": "c", "cpu": "x"}
            (run / "provenance.json").write_text(json.dumps({"segments": [seg]}))
            (run / "scalars.csv").write_text("step,losses/critic\n100,1.5\n200,1.25\n")
    if rule:
        saved = {"looks": [2], "cells": ["sac/hopper"], "margin_pct": 10.0, "level": 0.95}
        (root / "rule.json").write_text(json.dumps(saved))
    return root


CASES = [
    pytest.param(reader, damage, id=f"{reader[0]}: {damage[0]}")
    for reader in READERS
    for damage in DAMAGES
    if damage[1].name not in reader[2]
]


@pytest.mark.parametrize(("reader", "damage"), CASES)
def test_every_reader_meets_every_damage_in_one_sentence_or_a_default_said_once(
    reader, damage, safex, tmp_path
):
    name, command, _ = reader
    _, file, do, says = damage
    grid = make_grid(tmp_path / "exp", rule=name != "report, no rule")
    do(grid / file)
    out = tmp_path / "out"
    result = safex(*command(grid, out))
    if says is None:  # the documented default: read, and said once
        assert result.code == 0, result.err
        text = " ".join(result.err.split())
        if name.startswith("report"):
            assert text.count("lack warmup_steps in config.json (an older format)") == 1, text
        return
    one_sentence_error(result, file.name, says)
    assert not out.exists() or not any(out.iterdir()), sorted(out.rglob("*"))


@pytest.mark.parametrize("reader", READERS, ids=lambda r: r[0])
def test_each_reader_refuses_a_damaged_log_in_a_real_process(reader, tmp_path):
    """The command line as a user runs it: exit 2, one sentence, no traceback, nothing written."""
    name, command, _ = reader
    grid = make_grid(tmp_path / "exp", rule=name != "report, no rule")
    _edit_log("length", "nan")(grid / RUN / "episodes.csv")
    out = tmp_path / "out"
    args = [str(a) for a in command(grid, out)]
    done = subprocess.run([sys.executable, "-m", "safex_cli", *args], capture_output=True,
                          text=True, cwd=tmp_path, timeout=300)  # fmt: skip
    assert done.returncode == 2, (done.returncode, done.stderr)
    assert "Traceback" not in done.stderr and "episodes.csv is damaged" in done.stderr
    assert not out.exists() or not any(out.iterdir())


def test_an_undamaged_grid_reads_whole_with_every_reader(safex, tmp_path):
    """The matrix's baseline: the fixture itself is read by every reader (so each refusal above
    is the damage's, not the fixture's)."""
    for name, command, _ in READERS:
        grid = make_grid(tmp_path / name.replace(" ", "-").replace(",", ""),
                         rule=name != "report, no rule")  # fmt: skip
        result = safex(*command(grid, tmp_path / f"out-{name}"))
        assert result.code == 0, (name, result.err)
