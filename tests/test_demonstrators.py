"""Demonstrators and what a demonstration file says of its making: a stopped demonstrator
records nothing and resumes; a file keeps the steps trained, its completeness and provenance;
``pretrain`` and grids refuse, or make whole, a file that is not.

Real ``safex`` processes and real signals, waiting on the demonstrator's own log, never on a
sleep."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
from pathlib import Path

import h5py
import pytest

from safex_cli.config import demonstrator_config
from safex_cli.demonstrators import demonstrator_dir
from safex_cli.demos.store import read_attrs
from safex_cli.demos.whole import incomplete
from tests.conftest import one_sentence_error
from tests.test_interrupts import SAFEX, leftovers, terminal_ctrl_c, wait_for

STEPS = 1500  # warm-up of 300: the stop comes inside learning
RECORD = [
    "record-demos", "hopper", "--policy", "sac", "--demonstrator-steps", str(STEPS),
    "--episodes", "4", "--threads", "1", "--out", "demos.h5",
]  # fmt: skip


def _logged_steps(run_root: Path) -> int:
    """The environment steps the (one) demonstrator under ``run_root`` has logged."""
    logs = list(run_root.glob("*/episodes.csv"))
    if not logs:
        return 0
    with open(logs[0], newline="") as f:
        rows = list(csv.DictReader(f))
    return int(rows[-1]["env_steps"]) if rows else 0


def _rows(run: Path) -> list[dict]:
    with open(run / "episodes.csv", newline="") as f:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(f)]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_a_stopped_demonstrator_records_nothing_and_the_same_command_resumes_it(tmp_path, sig):
    """Stopped past its warm-up: status 130, one sentence, no demonstration file, the
    demonstrator's checkpoint kept; the same command then resumes its training (the rows before
    the stop stay) and records a file that says the steps it truly trained."""
    root = tmp_path / "data" / "demonstrators"
    proc = subprocess.Popen(
        [SAFEX, *RECORD], cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
        text=True, preexec_fn=terminal_ctrl_c,
    )  # fmt: skip
    wait_for(lambda: _logged_steps(root) > 300, proc)  # past the warm-up, learning
    proc.send_signal(sig)
    err = proc.communicate(timeout=120)[1]
    assert proc.returncode == 130, (proc.returncode, err)
    assert "Traceback" not in err and "recorded nothing" in err, err
    assert "the same command resumes" in " ".join(err.split()), err
    assert not (tmp_path / "demos.h5").exists() and not leftovers(tmp_path), leftovers(tmp_path)
    (run,) = [p for p in root.iterdir() if p.is_dir()]
    assert (run / "checkpoint.pt").is_file() and not (run / "done").exists()
    stopped_at = _logged_steps(root)
    assert 300 < stopped_at < STEPS
    if sig == signal.SIGTERM:  # the resumption is the same for both: checked once
        return
    before = _rows(run)
    done = subprocess.run([SAFEX, *RECORD], cwd=tmp_path, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert [p for p in root.iterdir() if p.is_dir()] == [run] and (run / "done").exists()
    assert _rows(run)[: len(before)] == before  # resumed, not trained anew
    attrs = read_attrs(tmp_path / "demos.h5")
    assert attrs["demonstrator_steps"] == _logged_steps(root) >= STEPS > stopped_at
    assert attrs["demonstrator_steps_asked"] == STEPS and attrs["demonstrator_finished"]
    assert attrs["episodes_asked"] == attrs["total_episodes"] == 4
    assert incomplete(attrs, tmp_path / "demos.h5") is None


def test_a_demonstrator_is_reused_only_with_the_same_settings():
    """Threads change the numbers, so they are part of what names a demonstrator; so is any
    --set."""
    base = demonstrator_dir(demonstrator_config("hopper", 1000, 0, threads=2))
    assert base == demonstrator_dir(demonstrator_config("hopper", 1000, 0, threads=2))
    assert base.name.startswith("hopper-sac-1000-seed-0-")
    others = [
        demonstrator_config("hopper", 1000, 0, threads=1),
        demonstrator_config("hopper", 1000, 0, settings={"sac.lr": "1e-3"}),
        demonstrator_config("hopper", 1000, 0, env_kwargs={"healthy_reward": 0.0}),
    ]
    assert len({base, *map(demonstrator_dir, others)}) == 4


def test_the_command_that_records_a_file_again_gives_its_demonstrator_every_setting():
    """recording_command names the demonstrator's --set settings, threads and environment
    arguments: parsed back, they make the very configuration it trained with."""
    import json
    import shlex
    from dataclasses import asdict

    from safex_cli.config import parse_assignments
    from safex_cli.demos.whole import recording_command

    made = demonstrator_config("hopper", 1000, 3, {"healthy_reward": 0.5}, threads=1,
                               settings={"sac.lr": "1e-3", "sac.gamma": "0.98"})  # fmt: skip
    attrs = {
        "task": "hopper", "env_id": "Hopper-v5", "episodes_asked": 10, "policy": "sac",
        "seed": 3, "demonstrator_steps_asked": 1000, "env_kwargs": json.dumps(made.env_kwargs),
        "demonstrator_settings": json.dumps(asdict(made), sort_keys=True),
    }  # fmt: skip
    words = shlex.split(recording_command(attrs, "d.h5"))
    assert words[words.index("--threads") + 1] == "1"
    sets = [words[i + 1] for i, w in enumerate(words) if w == "--set"]
    assert sorted(k.split("=")[0] for k in sets) == ["sac.gamma", "sac.lr"], words
    again = demonstrator_config("hopper", 1000, 3, {"healthy_reward": 0.5}, threads=1,
                                settings=parse_assignments(sets))  # fmt: skip
    assert again == made


@pytest.fixture
def cut_short(tmp_path) -> Path:
    """A random-policy recording of 3000 episodes stopped by a real Ctrl-C once its first copy
    is in place: a readable file of the episodes it finished, fewer than asked."""
    out = tmp_path / "hopper.h5"
    args = ["record-demos", "hopper", "--episodes", "3000", "--seed", "1", "--out", out]
    proc = subprocess.Popen(
        [SAFEX, *map(str, args)], cwd=tmp_path, stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE, text=True, preexec_fn=terminal_ctrl_c,
    )  # fmt: skip
    wait_for(out.exists, proc)
    proc.send_signal(signal.SIGINT)
    err = proc.communicate(timeout=120)[1]
    assert proc.returncode == 130 and "Traceback" not in err, (proc.returncode, err)
    held = read_attrs(out)["total_episodes"]
    assert 1 <= held < 3000
    # the recording's own stop, not a KeyboardInterrupt that Python may swallow
    assert f"at {held} of its 3000 episodes" in " ".join(err.split()), err
    return out


def test_pretrain_refuses_a_recording_cut_short_and_names_the_command_that_completes_it(
    cut_short, safex
):
    held = read_attrs(cut_short)["total_episodes"]
    r = safex("pretrain", cut_short, "--epochs", "2", "--val-every", "1", "--val-episodes", "1")
    one_sentence_error(r, str(cut_short), f"holds {held} of the 3000 episodes")
    command = " ".join(r.err.split()).split("'")[1]
    assert command.startswith("safex record-demos hopper --episodes 3000 --policy random")
    assert command.endswith(f"--out {cut_short} --force")
    assert not (Path("data") / "models").exists()  # nothing written


def test_pretrain_refuses_demonstrations_of_an_unfinished_demonstrator(tmp_path, safex):
    """Recorded with a run stopped part-way (--policy RUN): refused by pretrain, said by show."""
    run = tmp_path / "run"
    args = ["train", "--task", "hopper", "--profile", "smoke", "--out", run]
    assert safex(*args).code == 0
    (run / "done").unlink()  # as a run stopped before its end leaves it
    assert safex("record-demos", "hopper", "--policy", run, "--episodes", "12").code == 0
    demos = Path("data/demos/hopper.h5")
    shown = " ".join(safex("demos", "show", demos).out.split())
    assert "NOT finished" in shown, shown
    r = safex("pretrain", demos, "--epochs", "2", "--val-every", "1", "--val-episodes", "1")
    one_sentence_error(r, "demonstrator that had not finished training", str(run.resolve()))


def test_a_grid_records_again_a_file_cut_short_rather_than_reuse_it(cut_short, tmp_path):
    from safex_cli.grid import load_spec, prepare_tasks

    demos_dir = tmp_path / "demos"
    demos_dir.mkdir()
    cut_short.rename(demos_dir / "hopper.h5")
    grid = tmp_path / "grid.toml"
    grid.write_text(
        f'tasks = ["hopper"]\nalgos = ["sac"]\nseeds = [0]\nprofile = "smoke"\n'
        f'demos_dir = "{demos_dir}"\nexperiment = "cut"\n'
    )
    cwd = os.getcwd()
    os.chdir(tmp_path)  # its demonstrator goes to ./data/demonstrators
    try:
        models = prepare_tasks(load_spec(grid), progress=False)
    finally:
        os.chdir(cwd)
    attrs = read_attrs(demos_dir / "hopper.h5")
    assert attrs["policy"] == "sac" and attrs["total_episodes"] == attrs["episodes_asked"] == 12
    assert (tmp_path / models["hopper"]).is_file()


def test_a_file_of_an_older_safex_is_shown_as_unknown_and_still_pretrains(
    hopper_demos, tmp_path, safex
):
    """No provenance, no episodes asked, the request kept as demonstrator_steps: unknown."""
    old = tmp_path / "old.h5"
    old.write_bytes(hopper_demos.read_bytes())
    with h5py.File(old, "r+") as f:
        for key in ("provenance", "episodes_asked"):
            del f.attrs[key]
        f.attrs["policy"], f.attrs["demonstrator_steps"] = "sac", 20000
    shown = " ".join(safex("demos", "show", old).out.split())
    assert "unknown steps trained of 20000 asked, finished: unknown" in shown, shown
    assert "12 episodes (asked: unknown)" in shown and "made by unknown" in shown, shown
    r = safex("pretrain", old, "--epochs", "2", "--val-every", "1", "--val-episodes", "2")
    assert r.code == 0, r.err


def test_demos_show_says_what_made_a_file(hopper_demos, safex):
    shown = " ".join(safex("demos", "show", hopper_demos).out.split())
    assert "12 of 12 episodes asked" in shown, shown
    assert "made by safex" in shown and "threads" in shown and "mujoco" in shown, shown
