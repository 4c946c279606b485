"""Ctrl-C and SIGKILL inside every write: no temporary file survives, nothing committed is lost,
and the interrupted work resumes to the same result as work never stopped.

Each case runs the real ``safex`` in a subprocess through ``tests/faultpoint.py``, which raises
the interrupt at one exact point of a write (the temporary whole but not renamed; just renamed),
so the window a timed signal hits only sometimes is hit every time.
"""

from __future__ import annotations

import csv
import os
import shutil
import signal
import subprocess
import sys
import time
from functools import partial
from pathlib import Path

import pytest
import torch

FAULTPOINT = str(Path(__file__).with_name("faultpoint.py"))
ROOT = Path(__file__).parents[1]
SAFEX = str(Path(sys.executable).parent / "safex")
TRAIN = [
    "train", "--task", "hopper", "--profile", "smoke", "--episodes-per-phase", "8",
    "--checkpoint-every", "3",
]  # fmt: skip
LEFTOVERS = ("*.tmp", "*.tmp.*", "*.partial", "*.part", "*.labelling")


def faulted(
    when: str, name: str, k: int, *args, cwd: Path, env: dict | None = None
) -> subprocess.CompletedProcess:
    """``safex ARGS`` with the fault ``when`` at the ``k``-th write of a file named ``name``."""
    env = {**os.environ, **(env or {}), "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, FAULTPOINT, when, name, str(k), "--", *map(str, args)]
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=300)


def safex(*args, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [SAFEX, *map(str, args)], cwd=cwd, capture_output=True, text=True, timeout=300
    )


def leftovers(folder: Path) -> list[Path]:
    return [p for pattern in LEFTOVERS for p in folder.rglob(pattern)]


def rows(run: Path) -> list[dict]:
    with open(run / "episodes.csv") as f:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(f)]


def assert_interrupted(r: subprocess.CompletedProcess) -> None:
    """Stopped by the Ctrl-C as a user sees it: 130, the way on, no traceback."""
    assert r.returncode == 130, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr and "--resume" in r.stderr, r.stderr


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> list[dict]:
    """The rows of the smoke run never stopped."""
    folder = tmp_path_factory.mktemp("reference")
    assert safex(*TRAIN, "--out", folder / "run", cwd=folder).returncode == 0
    return rows(folder / "run")


# (when, file, k): every file a checkpoint writes, before and after its rename; k = 2 is the
# second checkpoint (the first with a checkpoint before it), k = 1 of the previous-checkpoint link
CHECKPOINT_FAULTS = [
    ("before-rename", "buffer-*.npz.tmp", 2),
    ("after-rename", "buffer-*.npz", 2),  # the buffer in place, its checkpoint not yet
    ("before-rename", "checkpoint.pt.tmp", 2),
    ("after-rename", "checkpoint.pt", 2),  # committed: the buffer it names must stay
    ("before-rename", "checkpoint.prev.pt.tmp", 1),
    ("after-rename", "checkpoint.prev.pt", 1),  # previous = current, the new one not in place
    ("before-rename", "config.json.tmp", 1),  # before the run has anything to resume
    ("kill-before-rename", "checkpoint.pt.tmp", 3),  # SIGKILL: --resume clears what it left
    ("ctrl-c-twice-inside", "buffer-*.npz.tmp", 2),  # real signals inside np.savez's zip file
]


@pytest.mark.parametrize("when, name, k", CHECKPOINT_FAULTS)
def test_an_interrupt_inside_a_checkpoint_write(tmp_path, reference, when, name, k):
    run = tmp_path / "run"
    r = faulted(when, name, k, *TRAIN, "--out", run, cwd=tmp_path)
    if when == "kill-before-rename":  # no cleanup ran: a temporary and an orphan buffer file
        assert r.returncode == -signal.SIGKILL
        assert leftovers(run) and len(list(run.glob("buffer-*.npz"))) == 3
        resumed = safex(*TRAIN, "--out", run, "--resume", cwd=tmp_path)
        assert resumed.returncode == 0, resumed.stderr
        assert not leftovers(run) and rows(run) == reference
        assert len(list(run.glob("buffer-*.npz"))) == 2  # the last checkpoint's and the one before
        return
    assert_interrupted(r)
    assert not leftovers(run), leftovers(run)
    if name == "config.json.tmp":  # nothing to resume: the run starts again
        assert not (run / "config.json").exists() and not (run / "checkpoint.pt").exists()
        assert safex(*TRAIN, "--out", run, cwd=tmp_path).returncode == 0
        assert rows(run) == reference
        return
    # the checkpoint in place loads and its buffer file exists; no other buffer file is left
    state = torch.load(run / "checkpoint.pt", weights_only=True)
    kept = {state["buffer_file"]}
    if (run / "checkpoint.prev.pt").exists():
        kept.add(torch.load(run / "checkpoint.prev.pt", weights_only=True)["buffer_file"])
    assert {p.name for p in run.glob("buffer-*.npz")} == kept
    resumed = safex(*TRAIN, "--out", run, "--resume", cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr
    assert "damaged" not in resumed.stderr  # the newest checkpoint was whole
    assert not leftovers(run) and rows(run) == reference


def test_an_interrupt_inside_trimming_the_logs_on_resume(tmp_path, reference):
    run = tmp_path / "run"
    r = faulted("before-rename", "checkpoint.pt.tmp", 3, *TRAIN, "--out", run, cwd=tmp_path)
    assert_interrupted(r)
    for log in ("episodes.csv.tmp", "scalars.csv.tmp"):
        r = faulted("before-rename", log, 1, *TRAIN, "--out", run, "--resume", cwd=tmp_path)
        assert_interrupted(r)
        assert not leftovers(run), leftovers(run)
    assert safex(*TRAIN, "--out", run, "--resume", cwd=tmp_path).returncode == 0
    assert rows(run) == reference


def test_an_interrupt_inside_the_writes_of_demos_models_and_reports(tmp_path):
    demos = tmp_path / "d.h5"
    assert safex("record-demos", "hopper", "-n", "12", "--out", demos, cwd=tmp_path).returncode == 0
    before = demos.read_bytes()
    r = faulted("before-rename", "d.h5.labelling", 1, "label", demos, "--c", "100", cwd=tmp_path)
    assert r.returncode == 130 and "Traceback" not in r.stderr, r.stderr
    assert demos.read_bytes() == before and not leftovers(tmp_path)  # the old file, untouched
    model = tmp_path / "m" / "safety.pt"
    pretrain = ["pretrain", demos, "--epochs", "3", "--val-every", "1", "--val-episodes", "2"]
    for when, name in [("before-rename", "pretrain.tmp.png"), ("before-rename", "safety.pt.tmp")]:
        r = faulted(when, name, 1, *pretrain, "--out", model, cwd=tmp_path)
        assert r.returncode == 130 and "Traceback" not in r.stderr, r.stderr
        assert not model.exists() and not leftovers(tmp_path), leftovers(tmp_path)
    assert safex(*pretrain, "--out", model, cwd=tmp_path).returncode == 0
    # a report over one finished run, interrupted in its table and in a figure
    results = tmp_path / "results"
    smoke = [*TRAIN[:-4], "--episodes-per-phase", "3"]
    assert (
        safex(*smoke, "--out", results / "hopper" / "sac" / "seed-0", cwd=tmp_path).returncode == 0
    )
    for name in ("table1.md.tmp", "figure2.tmp.png"):
        r = faulted("before-rename", name, 1, "report", results, cwd=tmp_path)
        assert r.returncode == 130 and "Traceback" not in r.stderr, r.stderr
        assert not leftovers(results), leftovers(results)
    assert safex("report", results, cwd=tmp_path).returncode == 0


@pytest.mark.slow
def test_ctrl_c_twice_four_times_in_a_row(tmp_path):
    """The impatient user, with real signals: 4 interrupts of one run, each resumed, leave no
    temporary file and end with the rows of a run never stopped. On even attempts the second
    Ctrl-C waits until the checkpoint that the first asked for is being written (a temporary
    file on disk), the window in which it used to leave ``checkpoint.pt.tmp`` behind; on odd
    ones both go at once, mid-episode (the process may see them as one)."""
    args = [*TRAIN[:-4], "--episodes-per-phase", "20", "--checkpoint-every", "1"]
    assert safex(*args, "--out", tmp_path / "reference", cwd=tmp_path).returncode == 0
    run, log = tmp_path / "run", tmp_path / "run" / "episodes.csv"
    for attempt in range(4):
        resume = ["--resume"] if (run / "checkpoint.pt").exists() else []
        if not resume:  # stopped before its first checkpoint: it starts again, from nothing
            shutil.rmtree(run, ignore_errors=True)
        logged = len(log.read_text().splitlines()) if resume else 0
        proc = subprocess.Popen(
            [SAFEX, *map(str, args), "--out", str(run), *resume],
            cwd=tmp_path,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
            preexec_fn=terminal_ctrl_c,
        )
        wait_for(partial(_new_row, log, logged), proc)  # past its start, in its loop
        proc.send_signal(signal.SIGINT)
        if attempt % 2 == 0:
            wait_for(lambda: bool(leftovers(run)) or proc.poll() is not None, proc)  # noqa: B023
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        err = proc.communicate(timeout=120)[1]
        assert proc.returncode in (130, -signal.SIGINT), (attempt, proc.returncode, err)
        assert "Traceback" not in err, err
        assert not leftovers(run), (attempt, leftovers(run))
        assert not (run / "done").exists(), "the run finished before its 4th interrupt"
    resume = ["--resume"] if (run / "checkpoint.pt").exists() else []  # else: none was whole
    assert safex(*args, "--out", run, *resume, cwd=tmp_path).returncode == 0
    assert rows(run) == rows(tmp_path / "reference")


def _new_row(log: Path, logged: int) -> bool:
    """A row past the ``logged`` lines, and past the header: the run is in its loop (the header
    is written before the run's signal handlers are set)."""
    return log.exists() and len(log.read_text().splitlines()) > max(logged, 1)


def terminal_ctrl_c() -> None:
    """In the child, before it starts: SIGINT as a terminal gives it. A suite started in the
    background (``cmd &``, as CI may be) hands its children SIGINT ignored, and Python keeps it
    so until safex sets its own handler; a Ctrl-C sent before would be lost."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def wait_for(condition, proc: subprocess.Popen, timeout: float = 120) -> None:
    """Poll ``condition`` every millisecond while ``proc`` runs."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return
        assert proc.poll() is None, ("the run ended first", proc.communicate())
        time.sleep(0.001)
    raise AssertionError("the condition did not come true in time")
