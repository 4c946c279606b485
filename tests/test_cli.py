"""What a user meets first: --version, progress in a log file, Weights & Biases."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from importlib.metadata import version
from pathlib import Path

import pytest
import torch

from safex_cli.progress import PlainProgress, clock
from tests.test_interrupts import faulted

SAFEX = str(Path(sys.executable).parent / "safex")
SMOKE = ["--task", "hopper", "--profile", "smoke", "--episodes-per-phase", "12"]
LINE = re.compile(
    r"^sac hopper seed (\d)  ep (\d+)/24  (explore|task)  len \d+  return -?\d+\.\d  \d+ steps/s"
    r"  \d+:\d\d elapsed(  \d+:\d\d left)?$"
)


def safex(*args, cwd: Path, env: dict | None = None, timeout: float = 600):
    """The installed command in a real process, its stderr a pipe (not a terminal)."""
    return subprocess.run(
        [SAFEX, *map(str, args)],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, **(env or {})},
    )


def test_version_is_the_installed_package_version(tmp_path):
    r = safex("--version", cwd=tmp_path)
    assert r.returncode == 0 and r.stdout.strip() == f"safex {version('safex')}", r


class Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def test_plain_progress_prints_a_line_every_n_items_or_30_s_whichever_is_later():
    lines: list[str] = []
    t = Clock()
    with PlainProgress(lines.append, clock=t) as bar:
        job = bar.add_task("sac hopper seed 0", total=200, stats="", unit="ep", seconds=30)
        for episode in range(1, 121):
            t.now += 0.5  # an episode every half second: 10 episodes take 5 s, < 30 s
            bar.update(job, completed=episode, stats=f"explore  len {episode}")
        assert len(lines) == 2  # at 30 s (episode 60) and at 60 s (episode 120)
        assert lines[0] == "sac hopper seed 0  ep 60/200  explore  len 60  0:30 elapsed  1:10 left"
        t.now += 100
        bar.update(job, completed=125)  # 100 s later, but only 5 episodes: not yet
        assert len(lines) == 2
    assert lines[-1].startswith("sac hopper seed 0  ep 125/200")  # the last state, on closing
    lines.clear()
    with PlainProgress(lines.append, clock=t) as bar:  # slow items: every 10 of them
        job = bar.add_task("pretrain safety", total=25, unit="epoch", seconds=30)
        for _ in range(25):
            t.now += 60
            bar.update(job, advance=1)
    assert [line.split("  ")[1] for line in lines] == ["epoch 10/25", "epoch 20/25", "epoch 25/25"]
    assert lines[-1].endswith("elapsed") and clock(3723) == "1:02:03"


def test_a_run_without_a_terminal_logs_whole_plain_lines(tmp_path):
    """stderr to a pipe (nohup, CI, `make demo > log`): no animation, nothing cut at 80
    columns, a complete line per interval (here every 10 episodes, 0 s) and at the end."""
    env = {"SAFEX_PROGRESS_SECONDS": "0", "CI": "true", "COLUMNS": "80"}
    r = safex("train", *SMOKE, "--out", "run", cwd=tmp_path, env=env)
    assert r.returncode == 0, r.stderr
    price, *lines = r.stderr.splitlines()  # what the run costs, before any work
    assert price.startswith("SAC on hopper, seed 0, profile smoke: 2 phases of 12 episodes")
    assert lines and all(LINE.match(line) for line in lines), lines
    assert [int(LINE.match(line).group(2)) for line in lines] == [10, 20, 24]
    assert "\x1b[" not in r.stderr and "…" not in r.stderr
    assert max(map(len, lines)) > 80  # whole, not cut to the width of no terminal


def test_a_grid_without_a_terminal_logs_which_run_is_where(tmp_path):
    """A local pool's runs report through the grid's driver: one line per run and interval."""
    grid = tmp_path / "grid.toml"
    grid.write_text(
        'tasks = ["hopper"]\nalgos = ["sac"]\nseeds = [0, 1]\nprofile = "smoke"\n'
        "variants = [false]\nepisodes_per_phase = 12\n"
    )
    env = {"SAFEX_PROGRESS_SECONDS": "0"}
    r = safex("grid", "--config", grid, "--workers", "2", cwd=tmp_path, env=env)
    assert r.returncode == 0, r.stderr
    runs = [LINE.match(line) for line in r.stderr.splitlines() if line.startswith("sac ")]
    assert all(runs), r.stderr
    for seed in ("0", "1"):
        assert [int(m.group(2)) for m in runs if m.group(1) == seed] == [10, 20, 24], r.stderr
    assert r.stderr.startswith("grid default, profile smoke: 2 runs"), r.stderr
    grid_lines = [line for line in r.stderr.splitlines() if line.startswith("grid default  ")]
    assert [line.split("  ")[1] for line in grid_lines] == ["1/2", "2/2"], r.stderr


# --- Weights & Biases ----------------------------------------------------------------------


def records(wandb_dir: Path) -> list[list[dict]]:
    """The records of each offline W&B run under ``wandb_dir``, oldest first (W&B's own
    reader, ``wandb leet inspect``)."""
    runs = sorted(wandb_dir.glob("offline-run-*"))
    wandb = str(Path(sys.executable).parent / "wandb")
    out = []
    for run in runs:
        r = subprocess.run(
            [wandb, "leet", "inspect", "--json", str(run)], capture_output=True, text=True
        )
        assert r.returncode == 0, r.stderr
        out.append([json.loads(line) for line in r.stdout.splitlines() if line.strip()])
    return out


def history(run: list[dict]) -> dict[int, dict]:
    """{step: values} of one W&B run's history records."""
    steps: dict[int, dict] = {}
    for rec in run:
        if rec["type"] == "history":
            step = int(rec["history"]["step"].get("num", 0))
            steps.setdefault(step, {}).update(rec["history"]["item"])
    return steps


def test_wandb_mirrors_config_scalars_and_episodes_and_rewinds_on_resume(tmp_path):
    """Ctrl-C inside the third checkpoint: W&B has the steps up to episode 9, the checkpoint
    only up to episode 6. The resumed W&B run rewinds to the checkpoint's step, so the steps
    W&B keeps are each episode and each scalar row once, as in the run's own logs."""
    pytest.importorskip("wandb")
    env = {"WANDB_MODE": "offline", "WANDB_DIR": str(tmp_path), "WANDB_SILENT": "true"}
    args = [*SMOKE, "--checkpoint-every", "3", "--log-every", "50", "--experiment", "exp"]
    train = ["train", *args, "--wandb", "t"]
    r = faulted("before-rename", "checkpoint.pt.tmp", 3, *train, cwd=tmp_path, env=env)
    assert r.returncode == 130, r.stderr
    run_dir = tmp_path / "results/exp/hopper/sac/seed-0"
    checkpoint_step = torch.load(run_dir / "checkpoint.pt", weights_only=True)["env_steps"]
    r = safex("train", *args, "--wandb", "t", "--resume", cwd=tmp_path, env=env)
    assert r.returncode == 0, r.stderr
    stopped, resumed = records(tmp_path / "wandb")
    run_id = (run_dir / "wandb-id").read_text().strip()
    config = json.loads((run_dir / "config.json").read_text())
    for rec in (stopped, resumed):
        run = next(r["run"] for r in rec if r["type"] == "run")
        assert run["run_id"] == run_id and run["project"] == "t" and run["run_group"] == "exp"
        assert run["display_name"] == "results/exp/hopper/sac/seed-0"
        logged = run["config"]["update"]
        assert {k: logged[k] for k in config} == config
    branch = next(r["run"] for r in resumed if r["type"] == "run")["branch_point"]
    assert branch == {"metric": "_step", "run": run_id, "value": checkpoint_step}
    first, second = history(stopped), history(resumed)
    assert max(first) > checkpoint_step  # sent after the checkpoint: what the rewind drops
    assert min(second) > checkpoint_step
    kept = {**{s: v for s, v in first.items() if s <= checkpoint_step}, **second}
    episodes = [line.split(",") for line in (run_dir / "episodes.csv").read_text().splitlines()]
    ends = {int(e[8]): float(e[3]) for e in episodes[1:]}  # env_steps -> return
    assert {s for s, v in kept.items() if "charts/episodic_return" in v} == set(ends)
    for step, ret in ends.items():
        assert kept[step]["charts/episodic_return"] == pytest.approx(ret)
        assert kept[step]["episodes/length"] > 0
    scalars = [line.split(",") for line in (run_dir / "scalars.csv").read_text().splitlines()]
    critic = scalars[0].index("losses/critic")
    for row in scalars[1:]:
        if row[critic]:
            assert kept[int(row[0])]["losses/critic"] == pytest.approx(float(row[critic]))


def test_wandb_without_the_extra_is_refused_in_one_sentence(tmp_path):
    """The extra missing: an import of wandb that fails, as in an install without it."""
    code = (
        "import sys; sys.modules['wandb'] = None; from safex_cli.cli import main; "
        "sys.argv = ['safex', *sys.argv[1:]]; main()"
    )
    for command in (["train", *SMOKE], ["grid", "--tasks", "hopper"]):
        r = subprocess.run(
            [sys.executable, "-c", code, *command, "--wandb", "p"],
            cwd=tmp_path,
            capture_output=True,
            text=True,
        )
        assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
        assert "pip install 'safex[wandb]'" in " ".join(r.stderr.split())
        assert not list(tmp_path.iterdir())


def _commands() -> list[list[str]]:
    """Every command line that takes --help: each command, and each of a group's commands."""
    import click
    import typer

    from safex_cli.cli import app

    root = typer.main.get_command(app)
    out = []
    for name, cmd in root.commands.items():
        if isinstance(cmd, click.Group):
            out += [[name, sub] for sub in cmd.commands]
        out.append([name])
    return out


@pytest.mark.parametrize("command", _commands(), ids=" ".join)
def test_every_help_is_whole_at_80_columns(command, safex, monkeypatch):
    """No option name or description is cut at 80 columns: the descriptions wrap, the names
    stand whole, and no line runs past the width."""
    import typer

    from safex_cli.cli import app

    monkeypatch.setenv("COLUMNS", "80")
    result = safex(*command, "--help")
    assert result.code == 0, result.err
    lines = result.out.splitlines()
    assert all(len(line) <= 80 for line in lines), [ln for ln in lines if len(ln) > 80]
    assert "…" not in result.out
    cmd = typer.main.get_command(app)
    for part in command:
        cmd = cmd.commands[part]
    for param in cmd.params:
        for opt in param.opts:
            if opt.startswith("--") and opt != "--help":
                assert opt in result.out, (opt, result.out)


def test_the_usage_pages_profile_table_is_the_profiles_own():
    from safex_cli.config import profile_table

    usage = (Path(__file__).parents[1] / "docs" / "usage.md").read_text()
    assert profile_table() in usage, "docs/usage.md's profile table is not config.profile_table()"
