"""Faults are input too: usage errors, bad numbers, a second writer, a full disk, a stopped grid.

Every case runs the installed ``safex`` entry point in a real process, on real files; each checks
the message, the exit status, that no traceback and no temporary file is left, and that every
surviving episode log is well-formed (episodes 0..n-1, each once).
"""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from safex_cli.cli import app
from tests.test_interrupts import terminal_ctrl_c

SAFEX = str(Path(sys.executable).parent / "safex")


def run(*args, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [SAFEX, *map(str, args)], cwd=cwd, capture_output=True, text=True, timeout=timeout
    )


def start(*args, cwd: Path) -> subprocess.Popen:
    """A safex process in its own process group, as a terminal runs a foreground job."""
    return subprocess.Popen(
        [SAFEX, *map(str, args)],
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        preexec_fn=terminal_ctrl_c,  # a terminal's SIGINT, though the suite runs in the background
    )


def one_sentence(r: subprocess.CompletedProcess, *fragments: str, code: int = 2) -> None:
    assert r.returncode == code, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stdout + r.stderr
    text = " ".join(r.stderr.split())
    for frag in fragments:
        assert frag in text, (frag, text)


def log_rows(run_dir: Path) -> list[dict]:
    with open(run_dir / "episodes.csv") as f:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(f)]


def well_formed(run_dir: Path) -> int:
    """The log holds episodes 0..n-1, each once, as whole rows; returns n."""
    episodes = [int(r["episode"]) for r in log_rows(run_dir)]
    assert episodes == list(range(len(episodes))), episodes
    assert not list(run_dir.glob("*.tmp")), list(run_dir.iterdir())
    return len(episodes)


def wait_rows(run_dir: Path, n: int, proc: subprocess.Popen, timeout: float = 180) -> None:
    deadline = time.time() + timeout
    log = run_dir / "episodes.csv"
    while time.time() < deadline:
        if log.exists() and len(log.read_text().splitlines()) > n:
            return
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    raise AssertionError(f"{run_dir} did not log {n} episodes in time")


# --- usage errors and bad numbers --------------------------------------------------------------


def _leaf_commands() -> list[str]:
    import typer.main

    root = typer.main.get_command(app)
    names = []
    for name, cmd in root.commands.items():
        sub = getattr(cmd, "commands", None)
        names += [f"{name} {s}" for s in sub] if sub else [name]
    return names


@pytest.mark.parametrize(
    "args, says",
    [
        (["train", "--task", "hopper", "--episode-per-phase", "3"], "No such option"),
        (["train", "--task", "hopper", "--seed", "abc"], "Invalid value for '--seed'"),
        (["pretrain"], "Missing argument"),
        (["trian"], "No such command 'trian'. Did you mean 'train'"),
    ],
)
def test_usage_errors_give_clicks_usage_and_exit_2(tmp_path, args, says):
    r = run(*args, cwd=tmp_path)
    one_sentence(r, "Usage: safex", says)
    assert not list(tmp_path.iterdir())


def test_every_subcommand_answers_a_usage_error_with_its_usage(tmp_path):
    commands = _leaf_commands()
    assert {"train", "grid", "report", "demos validate"} <= set(commands)
    for command in commands:
        r = run(*command.split(), "--no-such-option", cwd=tmp_path)
        one_sentence(r, f"Usage: safex {command}", "No such option: --no-such-option")


@pytest.mark.parametrize(
    "args, says",
    [
        (["train", "--task", "hopper", "--threads", "0"], "'--threads'"),
        (["train", "--task", "hopper", "--batch-size", "0"], "'--batch-size'"),
        (["train", "--task", "hopper", "--warmup-steps", "-1"], "'--warmup-steps'"),
        (["train", "--task", "hopper", "--episodes-per-phase", "0"], "'--episodes-per-phase'"),
        (["train", "--task", "hopper", "--checkpoint-every", "0"], "'--checkpoint-every'"),
        (["train", "--task", "hopper", "--seed", "-1"], "'--seed'"),
        (
            ["train", "--task", "hopper", "--buffer-size", "16", "--batch-size", "32"],
            "--buffer-size 16 is smaller than a batch",
        ),
        (["pretrain", "x.h5", "--epochs", "0"], "'--epochs'"),
        (["pretrain", "x.h5", "--val-every", "0"], "'--val-every'"),
        (["record-demos", "hopper", "--demonstrator-steps", "0"], "'--demonstrator-steps'"),
        (["record-demos", "hopper", "-n", "0"], "'--episodes'"),
        (["grid", "--tasks", "hopper", "--workers", "0"], "'--workers'"),
        (["grid", "--tasks", "hopper", "--seeds", "0,x"], "--seeds takes comma-separated"),
        (["grid", "--tasks", "hopper", "--seeds", "-1"], "seeds must be integers >= 0"),
    ],
)
def test_bad_numbers_are_refused_before_any_work(tmp_path, args, says):
    r = run(*args, cwd=tmp_path)
    one_sentence(r, says)
    assert not list(tmp_path.iterdir())  # nothing written, not even a folder


# --- one writer per output ---------------------------------------------------------------------

TRAIN = ["train", "--task", "hopper", "--profile", "smoke", "--checkpoint-every", "2"]


def test_a_second_writer_is_refused_and_touches_nothing(tmp_path):
    run_dir = tmp_path / "run"
    # a first writer that would run for hours, stopped once the second has been refused: one of
    # 15 episodes a phase finished before the three refusals did on a busy machine
    args = [*TRAIN, "--episodes-per-phase", "100000", "--out", run_dir]
    first = start(*args, cwd=tmp_path)
    wait_rows(run_dir, 4, first)
    config = (run_dir / "config.json").stat().st_mtime_ns
    for extra in ([], ["--resume"], ["--force"]):
        r = run(*args, *extra, cwd=tmp_path)
        one_sentence(r, f"{run_dir} is in use by process {first.pid}")
        # not rewritten, not removed (--force), the log not trimmed (--resume)
        assert (run_dir / "config.json").stat().st_mtime_ns == config
        episodes = [int(row["episode"]) for row in log_rows(run_dir)]
        assert episodes == list(range(len(episodes)))
    os.killpg(first.pid, signal.SIGINT)  # Ctrl-C: it stops at a checkpoint, its log whole
    assert first.wait(timeout=120) == 130, first.communicate()
    assert well_formed(run_dir) >= 4 and (run_dir / "checkpoint.pt").exists()
    assert not (tmp_path / ".run.lock").exists()  # the lock went with the writer


def _holding(target: Path, proc: subprocess.Popen, timeout: float = 120) -> None:
    """Wait until ``proc`` holds the lock of ``target`` (its pid written in the lock file)."""
    lock = target.parent / f".{target.name}.lock"
    deadline = time.time() + timeout
    while time.time() < deadline:
        if lock.exists() and lock.read_text().strip() == str(proc.pid):
            return
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    raise AssertionError(f"{proc.pid} did not take {lock}")


def test_a_second_recorder_or_pretrainer_is_refused(tmp_path, hopper_demos):
    # first writers that would run for hours: stopped once the second has been refused
    first = start("record-demos", "hopper", "-n", "1000000", "--out", "d.h5", cwd=tmp_path)
    _holding(tmp_path / "d.h5", first)
    r = run("record-demos", "hopper", "-n", "3", "--out", "d.h5", "--force", cwd=tmp_path)
    one_sentence(r, f"d.h5 is in use by process {first.pid}")
    deadline = time.time() + 120
    while not (tmp_path / "d.h5").exists():  # its first episode, copied into place
        assert time.time() < deadline and first.poll() is None
        time.sleep(0.05)
    first.kill()  # at any moment of its writing
    first.wait()
    assert run("demos", "validate", "d.h5", cwd=tmp_path).returncode == 0  # killed, still whole
    args = ["pretrain", hopper_demos, "--val-episodes", "2", "--out", "m.pt"]
    pretrainer = start(*args, "--epochs", "10000000", cwd=tmp_path)
    _holding(tmp_path / "m.pt", pretrainer)
    one_sentence(
        run(*args, "--epochs", "5", cwd=tmp_path), f"m.pt is in use by process {pretrainer.pid}"
    )
    # Ctrl-C: its handler is set before it takes the lock, so it stops at the end of an epoch
    pretrainer.send_signal(signal.SIGINT)
    err = pretrainer.communicate(timeout=120)[1]
    assert pretrainer.returncode == 130 and "Traceback" not in err, err
    assert "stopped pretraining" in err and "nothing written" in err, err
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith("m.pt")) == []
    assert not (tmp_path / ".m.pt.lock").exists()  # an interrupt leaves no lock behind


def test_resume_with_nothing_to_resume_names_the_command_that_starts_it(tmp_path):
    r = run(*TRAIN, "--episodes-per-phase", "2", "--out", "runs/none", "--resume", cwd=tmp_path)
    one_sentence(r, "runs/none holds no run to resume", "without --resume")
    assert not (tmp_path / "runs").exists()


def test_a_refusal_leaves_no_lock_and_no_folder_behind(tmp_path):
    """`train --safety` with no model is refused (exit 2): no lock file, no empty run folders;
    a finished run keeps its folder, and its lock goes with it."""
    r = run("train", "--task", "hopper", "--profile", "smoke", "--safety", cwd=tmp_path)
    one_sentence(r, "--safety")
    assert not (tmp_path / "results").exists(), sorted((tmp_path / "results").rglob("*"))
    r = run(*TRAIN, "--episodes-per-phase", "2", "--out", "runs/one", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == ["one"]


def test_two_grids_over_one_experiment_share_its_runs(tmp_path):
    grid = tmp_path / "grid.toml"
    grid.write_text(
        'tasks = ["hopper"]\nalgos = ["sac"]\nseeds = [0, 1, 2]\nprofile = "smoke"\n'
        'variants = [false]\nepisodes_per_phase = 4\nexperiment = "shared"\n'
    )
    args = ["grid", "--config", grid, "--workers", "1"]
    a = start(*args, cwd=tmp_path)
    # the second starts once the first works on a run, so that both grids are at work together
    wait_rows(tmp_path / "results" / "shared" / "hopper" / "sac" / "seed-0", 0, a)
    b = start(*args, cwd=tmp_path)
    outputs = [p.communicate(timeout=600) for p in (a, b)]
    assert a.returncode == 0 and b.returncode == 0, outputs
    made = sorted(line.split()[1] for out, _ in outputs for line in out.splitlines()
                  if line.startswith("done "))  # fmt: skip
    runs = sorted((tmp_path / "results" / "shared" / "hopper" / "sac").glob("seed-*"))
    # each run made by exactly one of the two grids (the other skipped it or found it busy)
    assert made == [str(r.relative_to(tmp_path)) for r in runs] and len(runs) == 3
    for r in runs:
        assert well_formed(r) == 8 and (r / "done").exists()


# --- a full disk -------------------------------------------------------------------------------


@pytest.fixture
def small_disk(tmp_path):
    """A 5 MB tmpfs: room for one checkpoint (3 MB) but not for its successor beside it."""
    disk = tmp_path / "disk"
    disk.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=5m", "tmpfs", str(disk)],
                       capture_output=True)  # fmt: skip
    if r.returncode != 0:
        pytest.skip("this machine does not let the tests mount a small tmpfs")
    yield disk
    subprocess.run(["umount", "-l", str(disk)], check=False)


def test_a_full_disk_stops_the_run_cleanly_and_resume_goes_on(tmp_path, small_disk):
    args = [*TRAIN, "--episodes-per-phase", "10"]
    run_dir = small_disk / "run"
    r = run(*args, "--out", run_dir, cwd=tmp_path)
    one_sentence(r, f"Could not write {run_dir}/", "No space left on device")
    assert not list(small_disk.rglob("*.tmp")) and not list(small_disk.rglob("*.partial"))
    well_formed(run_dir)
    # the last complete checkpoint still loads, and names a buffer file that exists
    import torch

    state = torch.load(run_dir / "checkpoint.pt", weights_only=True)
    assert (run_dir / state["buffer_file"]).exists()
    assert len(list(run_dir.glob("buffer-*.npz"))) == 1
    # space is freed: the run resumes, with no missing or repeated episode
    subprocess.run(["mount", "-o", "remount,size=64m", str(small_disk)], check=True)
    assert run(*args, "--out", run_dir, "--resume", cwd=tmp_path).returncode == 0
    assert well_formed(run_dir) == 20
    reference = tmp_path / "reference"
    assert run(*args, "--out", reference, cwd=tmp_path).returncode == 0
    assert log_rows(run_dir) == log_rows(reference)


# --- stopping a grid ---------------------------------------------------------------------------


STOPPED_GRID = (
    'tasks = ["hopper"]\nalgos = ["sac"]\nseeds = [0, 1, 2]\nprofile = "smoke"\n'
    "variants = [false]\nepisodes_per_phase = 8\n"
)


@pytest.fixture(scope="module")
def never_stopped(tmp_path_factory) -> list[list[dict]]:
    """The rows of each run of the stopped grid's config run by a local grid never stopped
    (on Ray a grid gives the same rows: test_grid_local_then_ray_give_identical_metrics)."""
    folder = tmp_path_factory.mktemp("never-stopped")
    (folder / "grid.toml").write_text(STOPPED_GRID)
    r = run("grid", "--config", folder / "grid.toml", "--workers", "2", cwd=folder, timeout=600)
    assert r.returncode == 0, (r.stdout, r.stderr)
    runs = folder / "results" / "default" / "hopper" / "sac"
    return [log_rows(runs / f"seed-{seed}") for seed in (0, 1, 2)]


def _stop_grid_and_go_on(
    tmp_path: Path, executor: str, never_stopped: list[list[dict]], twice: bool = False
) -> None:
    grid = tmp_path / "grid.toml"
    grid.write_text(STOPPED_GRID)
    args = ["grid", "--config", grid, "--workers", "2", "--executor", executor]
    runs = tmp_path / "results" / "default" / "hopper" / "sac"
    proc = start(*args, cwd=tmp_path)
    for seed in (0, 1):  # two running, the third queued
        wait_rows(runs / f"seed-{seed}", 3, proc, timeout=240)
    logged = len((runs / "seed-0" / "episodes.csv").read_text().splitlines())
    os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C: the terminal signals the whole group
    if twice:  # the impatient user: the second stops the grid and its runs at once, once the
        # first has been acted on (a run has finished the episode it was in), or the grid ended
        log = runs / "seed-0" / "episodes.csv"
        while proc.poll() is None and len(log.read_text().splitlines()) <= logged:
            time.sleep(0.01)
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
    out, err = proc.communicate(timeout=240)
    assert proc.returncode == 130, (out, err)
    assert "Traceback" not in out + err, out + err
    assert "the same command" in " ".join(err.split())
    if not twice:
        assert "interrupted" in out
    for seed in (0, 1):
        if not twice:  # killed at once, a run may not have reached its first checkpoint
            assert (runs / f"seed-{seed}" / "checkpoint.pt").exists()
        assert not (runs / f"seed-{seed}" / "done").exists()
        assert well_formed(runs / f"seed-{seed}") < 16
    # the same command again resumes every run, to the logs of a grid never stopped
    again = run(*args, cwd=tmp_path, timeout=600)
    assert again.returncode == 0, (again.stdout, again.stderr)
    for seed in (0, 1, 2):  # without a terminal, each run's last line reaches the driver's log
        assert f"sac hopper seed {seed}  ep 16/16  task  len" in again.stderr, again.stderr
    for seed in (0, 1, 2):
        assert well_formed(runs / f"seed-{seed}") == 16
        assert log_rows(runs / f"seed-{seed}") == never_stopped[seed]


def test_ctrl_c_on_a_local_grid_checkpoints_its_runs_and_the_grid_resumes(tmp_path, never_stopped):
    _stop_grid_and_go_on(tmp_path, "local", never_stopped)


def test_ctrl_c_twice_on_a_local_grid_stops_at_once_and_the_grid_resumes(tmp_path, never_stopped):
    _stop_grid_and_go_on(tmp_path, "local", never_stopped, twice=True)


@pytest.mark.xdist_group("ray")  # one Ray at a time (conftest.py)
def test_ctrl_c_on_a_ray_grid_checkpoints_its_runs_and_the_grid_resumes(tmp_path, never_stopped):
    pytest.importorskip("ray")
    _stop_grid_and_go_on(tmp_path, "ray", never_stopped)
