"""The training run: episode logs, determinism, checkpoints, kill-and-resume, bad input."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from safex_cli import config
from safex_cli.config import make_config
from safex_cli.policies import evaluate, load_policy
from safex_cli.train import COLUMNS, train
from tests.conftest import one_sentence_error

SMOKE = [
    "--task",
    "hopper",
    "--profile",
    "smoke",
    "--episodes-per-phase",
    "12",
    "--checkpoint-every",
    "3",
]


def rows(run: Path) -> list[dict]:
    """episodes.csv without its one timing column."""
    with open(run / "episodes.csv") as f:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(f)]


def test_run_writes_config_log_and_done(safex):
    r = safex("train", *SMOKE, "--out", "run")
    assert r.code == 0, r.err
    run = Path("run")
    cfg = json.loads((run / "config.json").read_text())
    for key in ("task", "env_id", "algo", "safety", "seed", "episodes_per_phase"):
        assert key in cfg
    assert cfg["env_id"] == "Hopper-v5" and cfg["episodes_per_phase"] == 12
    with open(run / "episodes.csv") as f:
        assert next(csv.reader(f)) == COLUMNS
    log = rows(run)
    assert [int(r["episode"]) for r in log] == list(range(24))
    assert [r["phase"] for r in log] == ["explore"] * 12 + ["task"] * 12
    steps = [int(r["env_steps"]) for r in log]
    assert steps == [sum(int(r["length"]) for r in log[: i + 1]) for i in range(24)]
    assert (run / "done").exists() and (run / "checkpoint.pt").exists()


def test_default_run_directory(safex):
    assert safex("train", *SMOKE, "--seed", "4", "--experiment", "exp").code == 0
    assert (Path("results/exp/hopper/sac/seed-4/done")).exists()


def test_same_seed_same_log_other_seed_differs(tmp_path):
    cfg = make_config("hopper", profile="smoke", episodes_per_phase=6)
    a = train(cfg, tmp_path / "a", progress=False)
    b = train(cfg, tmp_path / "b", progress=False)
    assert a.finished and b.finished
    assert rows(tmp_path / "a") == rows(tmp_path / "b")
    c = train(
        make_config("hopper", profile="smoke", episodes_per_phase=6, seed=1),
        tmp_path / "c",
        progress=False,
    )
    assert c.finished and rows(tmp_path / "c") != rows(tmp_path / "a")


def _spawn(out: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "safex_cli", "train", *SMOKE, "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )


def kill_and_resume(
    safex, args: list, run: Path, after_rows: int = 7, before_resume=None
) -> list[dict]:
    """Start ``safex train ARGS --out RUN`` in a real process, SIGKILL it once it has logged
    ``after_rows`` episodes, (call ``before_resume()``,) resume it in-process, and return its
    rows."""
    cmd = [sys.executable, "-m", "safex_cli", "train", *map(str, args), "--out", str(run)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _wait_rows(run, after_rows, proc)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    if before_resume is not None:
        before_resume()
    r = safex("train", *args, "--out", run, "--resume")
    assert r.code == 0, r.err
    return rows(run)


def _wait_rows(out: Path, n: int, proc: subprocess.Popen) -> None:
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        log = out / "episodes.csv"
        if log.exists() and len(log.read_text().splitlines()) > n:
            return
        time.sleep(0.05)
    raise AssertionError("the run did not get far enough")


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM, "ctrl-c twice"])
def test_interrupted_run_resumes_to_the_same_log(safex, tmp_path, sig):
    reference = tmp_path / "reference"
    assert safex("train", *SMOKE, "--out", reference).code == 0
    run = tmp_path / "interrupted"
    proc = _spawn(run)
    _wait_rows(run, 8, proc)
    if sig == "ctrl-c twice":  # the impatient user: the second stops at once, here while the
        # checkpoint that the first asked for is being written (its temporary file on disk)
        os.kill(proc.pid, signal.SIGINT)
        while proc.poll() is None and not list(run.glob("*.tmp")):
            time.sleep(0.001)
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGINT)
    else:
        os.kill(proc.pid, sig)
    proc.wait(timeout=60)
    assert not (run / "done").exists()
    if sig == signal.SIGTERM:  # finishes its episode, checkpoints, says how to go on
        assert proc.returncode == 130 and "--resume" in proc.stderr.read() + ""
    if sig == "ctrl-c twice":
        err = proc.stderr.read()
        assert "--resume" in err and "Traceback" not in err, err
        # 130; or death by SIGINT if the first had already checkpointed and the run was exiting
        assert proc.returncode == 130 or (proc.returncode == -signal.SIGINT and "stopped" in err)
        assert not list(run.glob("*.tmp")), list(run.iterdir())
    assert safex("train", *SMOKE, "--out", run).code == 2  # not without --resume
    r = safex("train", *SMOKE, "--out", run, "--resume")
    assert r.code == 0, r.err
    assert rows(run) == rows(reference)


@pytest.mark.parametrize("damaged", ["checkpoint", "its buffer file"])
def test_a_damaged_checkpoint_falls_back_to_the_one_before(safex, tmp_path, damaged):
    reference = tmp_path / "reference"
    assert safex("train", *SMOKE, "--out", reference).code == 0
    run = tmp_path / "run"
    proc = _spawn(run)
    _wait_rows(run, 8, proc)  # checkpoints at 3 and 6 at least: one to fall back on
    os.kill(proc.pid, signal.SIGTERM)
    assert proc.wait(timeout=60) == 130
    state = torch.load(run / "checkpoint.pt", weights_only=True)
    previous = torch.load(run / "checkpoint.prev.pt", weights_only=True)
    assert previous["episode"] < state["episode"]
    assert {p.name for p in run.glob("buffer-*.npz")} == {
        state["buffer_file"],
        previous["buffer_file"],
    }
    target = run / ("checkpoint.pt" if damaged == "checkpoint" else state["buffer_file"])
    target.write_bytes(target.read_bytes()[: target.stat().st_size // 2])
    r = safex("train", *SMOKE, "--out", run, "--resume")
    assert r.code == 0, r.err
    said = " ".join(r.err.split())
    assert "damaged or truncated" in said, said
    assert f"resuming from the checkpoint before it, at episode {previous['episode']}" in said
    assert rows(run) == rows(reference)
    assert not list(run.glob("*.tmp"))


def test_trained_policy_loads_and_evaluates(safex):
    assert safex("train", *SMOKE, "--out", "run").code == 0
    policy = load_policy(Path("run"), "Hopper-v5", deterministic=True)
    assert evaluate(policy, "Hopper-v5", episodes=2) == evaluate(policy, "Hopper-v5", episodes=2)
    r = safex("record-demos", "hopper", "-n", "2", "--policy", "run", "--out", "d.h5")
    assert r.code == 0, r.err
    one_sentence_error(
        safex("record-demos", "walker2d", "-n", "2", "--policy", "run", "--out", "w.h5"),
        "Hopper-v5",
        "Walker2d-v5",
    )
    assert not Path("w.h5").exists()
    wider = "exclude_current_positions_from_observation=false"  # 12 observations, not 11
    args = ["-n", "2", "--policy", "run", "--env-kwarg", wider, "--out", "x.h5"]
    one_sentence_error(
        safex("record-demos", "hopper", *args),
        "11 observations",
        "has 12 and 3",
    )
    assert not Path("x.h5").exists()


def test_bad_input(safex, tmp_path):
    one_sentence_error(safex("train", "--algo", "ppo", "--task", "hopper"), "Unknown algorithm")
    one_sentence_error(safex("train", "--task", "nosuch"), "Unknown task")
    r = safex("train", "--task", "hoper")  # did you mean: for safex's own names, as click's
    one_sentence_error(r, "Unknown task 'hoper' (did you mean 'hopper'?)")
    r = safex("train", "--task", "hopper", "--algo", "protto")
    one_sentence_error(r, "Unknown algorithm 'protto' (did you mean 'proto'?)")
    assert "did you mean" not in safex("train", "--algo", "ppo", "--task", "hopper").err
    one_sentence_error(safex("train", *SMOKE, "--profile", "huge"), "Unknown profile")
    nothing = safex("train", *SMOKE, "--out", "none", "--resume")
    one_sentence_error(nothing, "holds no run to resume", "without --resume")
    assert safex("train", *SMOKE, "--out", "run").code == 0
    before = (Path("run") / "episodes.csv").read_text()
    one_sentence_error(safex("train", *SMOKE, "--out", "run"), "finished run", "--force")
    one_sentence_error(safex("train", *SMOKE, "--out", "run", "--resume"), "finished run")
    # an unfinished run: contradicting options and a damaged checkpoint
    (Path("run") / "done").unlink()
    one_sentence_error(
        safex("train", *SMOKE, "--seed", "5", "--out", "run", "--resume"), "--seed 5", "contradicts"
    )
    one_sentence_error(
        safex("train", "--task", "hopper", "--episodes-per-phase", "9", "--out", "run", "--resume"),
        "--episodes-per-phase 9",
    )
    one_sentence_error(
        safex("train", *SMOKE, "--compile", "--out", "run", "--resume"), "--compile True"
    )
    for name in ("checkpoint.pt", "checkpoint.prev.pt"):  # both: nothing to fall back on
        ckpt = Path("run") / name
        ckpt.write_bytes(ckpt.read_bytes()[:1000])
    one_sentence_error(
        safex("train", *SMOKE, "--out", "run", "--resume"), "checkpoint.pt", "damaged or truncated"
    )
    assert (Path("run") / "episodes.csv").read_text() == before  # nothing of the run lost
    one_sentence_error(safex("train", *SMOKE, "--device", "tpu"), "Unknown device")


def test_train_says_its_profile_and_price_first_and_remembers_its_speed(safex, monkeypatch):
    """The first line, before any work: the run, its profile, episodes and steps, and its time
    here where a run of its kind has been timed on this CPU; a run times its first 1,000
    learning steps and remembers them. A damaged cache is read as empty and written anew."""
    monkeypatch.setenv("SAFEX_CACHE", str(Path("cache").resolve()))
    args = ["train", "--task", "hopper", "--profile", "smoke", "--episodes-per-phase", "400",
            "--set", "warmup_steps=100", "--max-env-steps", "1300"]  # fmt: skip
    first = safex(*args, "--out", "a")
    assert first.code == 0, first.err
    lines = first.err.splitlines()
    assert lines[0].startswith("SAC on hopper, seed 0, profile smoke: 2 phases of 400 episodes,")
    assert "about 1,300 environment steps (its step budget)" in lines[0], lines[0]
    assert "not yet measured on this CPU" in lines[0]
    assert any("steps/s here" in line for line in lines[1:]), first.err
    cache = json.loads(Path("cache/speeds.json").read_text())
    threads = config.DEFAULT_THREADS  # SAFEX_THREADS's (1 under xdist: conftest), else 2
    assert [k for k in cache if f"hopper SAC; {threads} threads; eager" in k], cache
    again = safex(*args, "--out", "b")
    head = again.err.splitlines()[0]
    assert again.code == 0 and "steps/s measured on 20" in head and "not yet" not in head, head
    Path("cache/speeds.json").write_text('{"cut')
    damaged = safex(*args, "--out", "c")
    assert damaged.code == 0 and "not yet measured" in damaged.err.splitlines()[0]
    assert json.loads(Path("cache/speeds.json").read_text())  # written anew, whole
    resumed = safex(*args, "--out", "c", "--resume")  # finished: refused, no price said
    one_sentence_error(resumed, "finished run")


def test_grid_says_its_profile_and_price_first(safex, monkeypatch):
    monkeypatch.setenv("SAFEX_CACHE", str(Path("cache").resolve()))
    grid = ["grid", "--tasks", "hopper", "--algos", "sac", "--seeds", "0", "--profile", "smoke",
            "--experiment", "g", "--episodes-per-phase", "1"]  # fmt: skip
    r = safex(*grid, "--set", "phases=explore")  # plain and +safety: demonstrators included
    assert r.code == 0, r.err
    head = r.err.splitlines()[0]
    assert head.startswith("grid g, profile smoke: 2 runs, about"), head
    assert "not yet measured on this CPU ('safex grid --dry-run' does)" in head, head
    assert safex(*grid, "--set", "phases=explore", "--dry-run").code == 0  # calibrates
    r = safex(*grid, "--set", "phases=both")  # the task phases to go, at the measured speeds
    head = r.err.splitlines()[0]
    assert r.code == 0 and "of one core" in head and "at the speeds" in head, head


@pytest.mark.slow
def test_sac_learns_inverted_pendulum(tmp_path):
    """SB3 SAC with these settings reached 1000 at 16k steps on this kind of machine.

    One thread, as each run of a grid has: with two, the same seed's rounding differs, and one
    seed of a chaotic task may miss the budget (it did once, max 109 in 25k steps, where one
    thread reaches 1000 at 13.4k, after returns near 100 from 2k to 11k steps). Evaluated every
    1000 steps, it stops within 1000 steps of reaching 900."""
    cfg = make_config(
        "InvertedPendulum-v5",
        profile="paper",
        warmup_steps=1000,
        max_env_steps=25_000,
        episodes_per_phase=100_000,
        compile=False,
        threads=1,
    )
    evaluations: list[tuple[int, float]] = []

    def evaluate_every_1k(agent, env_steps: int) -> bool:
        if env_steps >= 1000 * (len(evaluations) + 1):
            policy = lambda obs: agent.act(obs, deterministic=True)  # noqa: E731
            evaluations.append((env_steps, evaluate(policy, cfg.env_id, episodes=3)))
            return evaluations[-1][1] >= 900
        return False

    result = train(cfg, tmp_path / "ip", progress=False, on_episode=evaluate_every_1k)
    assert result.env_steps <= 25_000
    assert max(r for _, r in evaluations) >= 900, evaluations


def test_a_run_of_the_plain_module_resumes_to_the_same_log(safex, tmp_path):
    """impl=reference (SAC's plain module, CleanRL's layout and torch.optim): killed and resumed
    from its checkpoint, the same episodes as a run never stopped."""
    args = ["--task", "hopper", "--profile", "smoke", "--episodes-per-phase", "6",
            "--checkpoint-every", "2", "--set", "impl=reference"]  # fmt: skip
    assert safex("train", *args, "--out", tmp_path / "reference").code == 0
    assert kill_and_resume(safex, args, tmp_path / "killed") == rows(tmp_path / "reference")


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_gpu_run_resumes_to_the_same_log(safex, tmp_path):
    # the policy's noise and Proto's candidates are drawn from the CUDA generator
    args = [*SMOKE, "--device", "cuda", "--algo", "proto"]
    assert safex("train", *args, "--out", tmp_path / "reference").code == 0
    assert kill_and_resume(safex, args, tmp_path / "killed") == rows(tmp_path / "reference")


def test_env_kwargs_reach_the_environment_and_tell_runs_apart(safex, hopper_demos):
    """--set env_kwargs.healthy_reward=0: checked against the environment's constructor, in
    config.json, fixed on resume, and the report's task; the warm-up's random episodes draw the
    same numbers as the default run's (common random numbers), so their returns differ exactly
    by the alive bonus of each healthy step."""
    args = ["train", "--task", "hopper", "--profile", "smoke", "--episodes-per-phase", "2"]
    one_sentence_error(
        safex(*args, "--set", "env_kwargs.healthy_rewrd=0"), "no argument 'healthy_rewrd'",
        "did you mean 'healthy_reward'?",
    )  # fmt: skip
    one_sentence_error(safex(*args, "--set", "env_kwargs.max_episode_steps=9"), "step cap")
    one_sentence_error(safex(*args, "--set", "env_kwargs.healthy_reward=none"), "TOML literal")
    assert safex(*args, "--out", "default").code == 0
    assert safex(*args, "--set", "env_kwargs.healthy_reward=0", "--out", "unpaid").code == 0
    assert json.loads(Path("unpaid/config.json").read_text())["env_kwargs"] == {"healthy_reward": 0}
    default, unpaid = rows(Path("default")), rows(Path("unpaid"))
    first, other = default[0], unpaid[0]
    assert first["length"] == other["length"] and int(first["env_steps"]) <= 64  # in warm-up
    bonus = float(first["return"]) - float(other["return"])
    n = int(first["length"])
    assert bonus == pytest.approx(n - int(first["terminated"]), abs=1e-6)  # the fall is unhealthy
    (Path("unpaid") / "done").unlink()
    one_sentence_error(
        safex(*args, "--set", "env_kwargs.healthy_reward=2", "--out", "unpaid", "--resume"),
        "env_kwargs healthy_reward=2 contradicts",
        "healthy_reward=0",
    )
    # demonstrations made another way are never used silently
    r = safex("record-demos", "hopper", "-n", "12", "--env-kwarg", "healthy_reward=0",
              "--out", "unpaid.h5")  # fmt: skip
    assert r.code == 0, r.err
    pretrain = ["--epochs", "5", "--val-every", "5", "--val-episodes", "2"]
    assert safex("pretrain", "unpaid.h5", *pretrain, "--out", "unpaid.pt").code == 0
    safety = [*args, "--safety", "--safety-model", "unpaid.pt"]
    one_sentence_error(safex(*safety, "--out", "mixed"), "unpaid.pt", "healthy_reward=0")
    r = safex(*safety, "--set", "env_kwargs.healthy_reward=0", "--out", "results/e/hopper/x/s")
    assert r.code == 0, r.err
    from safex_cli.report.metrics import find_runs

    runs, _ = find_runs(Path("results"))
    assert [r.task for r in runs] == ["hopper[healthy_reward=0]"]


def test_a_log_begun_by_an_older_safex_is_resumed_under_this_ones_header(safex, tmp_path):
    """A run whose episodes.csv lacks a column this safex writes (mean_safety, as before it
    existed) resumes with the column added, empty in the old rows, so the rows it appends match
    their header and the report still reads the run; its scalars.csv, with a column this safex
    no longer writes and without one it does, resumes under this safex's header too."""
    import pandas as pd

    from safex_cli.report.metrics import find_runs

    args = [*SMOKE, "--episodes-per-phase", "6", "--checkpoint-every", "2", "--log-every", "20"]
    assert safex("train", *args, "--out", "whole").code == 0

    def as_an_older_safex_wrote_it() -> None:
        log = pd.read_csv(run / "episodes.csv", keep_default_na=False)
        log.drop(columns="mean_safety").to_csv(run / "episodes.csv", index=False)
        scalars = pd.read_csv(run / "scalars.csv", keep_default_na=False, dtype=str)
        scalars.rename(columns={"losses/q_mean": "explore/module_loss"}).to_csv(
            run / "scalars.csv", index=False
        )

    run = tmp_path / "results" / "e" / "hopper" / "sac" / "seed-0"
    resumed = kill_and_resume(
        safex, args, run, after_rows=7, before_resume=as_an_older_safex_wrote_it
    )
    assert list(resumed[0]) == [c for c in COLUMNS if c != "wall_s"]  # rows() drops wall_s
    assert resumed == rows(Path("whole"))
    whole = pd.read_csv("whole/scalars.csv", keep_default_na=False, dtype=str)
    after = pd.read_csv(run / "scalars.csv", keep_default_na=False, dtype=str)
    assert list(after) == list(whole) and len(after) == len(whole)
    old = after["losses/q_mean"] == ""  # the rows written before the kill, by the "older" safex
    assert 0 < old.sum() < len(after) and not old[old.sum() :].any()
    untimed = [c for c in whole if c not in ("charts/SPS", "losses/q_mean")]
    assert after[untimed].equals(whole[untimed])
    assert after["losses/q_mean"][~old].equals(whole["losses/q_mean"][~old])
    runs, notes = find_runs(tmp_path / "results")
    assert len(runs) == 1 and not notes


def test_a_run_says_which_code_cpu_and_machine_made_it_each_start_and_where_each_stopped(
    safex, tmp_path
):
    """provenance.json: safex's commit (this checkout's), the CPU (name and identity), the
    machine (its boot), threads and libraries, a segment for each start from the episode it
    started at; a clean stop records where it ended, a SIGKILL nothing (the next segment's start
    says where the run went on from)."""
    from safex_cli.machine import cpu_identity, cpu_model, machine_id
    from safex_cli.provenance import git_commit

    run = tmp_path / "run"
    cmd = [sys.executable, "-m", "safex_cli", "train", *SMOKE, "--threads", "2", "--out", str(run)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _wait_rows(run, 5, proc)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert safex("train", *SMOKE, "--threads", "1", "--out", run, "--resume").code == 0
    first, resumed = json.loads((run / "provenance.json").read_text())["segments"]
    head = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True).stdout
    assert first["commit"] == git_commit() and first["commit"].startswith(head.strip())
    assert first["cpu"] == cpu_model() and first["torch"] == torch.__version__.split("+")[0]
    assert first["cpu_id"] == cpu_identity() and set(first["cpu_id"]) >= {"family", "stepping"}
    assert first["machine"] == resumed["machine"] == machine_id() != ""
    assert (first["from_episode"], first["threads"], resumed["threads"]) == (0, 2, 1)
    assert resumed["from_episode"] in (3, 6)  # a checkpoint's episode (every 3), not 0
    assert "stopped" not in first and resumed["to_episode"] == len(rows(run))
    assert resumed["stopped"] >= resumed["started"]


def test_a_run_of_the_exploration_phase_only_is_continued_into_its_task_phase_as_if_never_stopped(
    safex, tmp_path
):
    """phases=explore ends the run at its phase switch, marked 'explored' (not done); the report
    gives its Exp. Length and says its task phase was not played; --resume --set phases=both
    plays the task phase, to the bytes of a run never stopped (its wall times aside)."""
    short = ["--task", "hopper", "--profile", "smoke", "--episodes-per-phase", "4"]
    never = tmp_path / "never"
    assert safex("train", *short, "--out", never).code == 0
    run = tmp_path / "results" / "hopper" / "sac" / "seed-0"
    explored = safex("train", *short, "--set", "phases=explore", "--out", run)
    assert explored.code == 0, explored.err
    assert "ep 4/4  explore  len" in explored.err, explored.err  # its last line: the phase played
    assert (run / "explored").exists() and not (run / "done").exists()
    assert rows(run) == rows(never)[:4]
    again = safex("train", *short, "--set", "phases=explore", "--out", run)
    one_sentence_error(again, "finished its exploration phase", "--set phases=both")
    report = safex("report", tmp_path / "results", "--no-figures", "--out", tmp_path / "rep")
    assert report.code == 0, report.err
    table = (tmp_path / "rep" / "table1.md").read_text()
    assert "| SAC | not played | " in table and "not played | 1 |" in table, table
    assert "exploration phase only" in (tmp_path / "rep" / "report.md").read_text()
    # published with its marker: the copies alone give the same table
    kept = safex("report", tmp_path / "results", "--no-figures", "--out", tmp_path / "pub",
                 "--keep-runs")  # fmt: skip
    assert kept.code == 0, kept.err
    assert (tmp_path / "pub" / "runs" / "hopper" / "sac" / "seed-0" / "explored").exists()
    again = safex("report", tmp_path / "pub" / "runs", "--no-figures", "--out", tmp_path / "re")
    assert again.code == 0, again.err
    assert (tmp_path / "re" / "table1.md").read_text() == table
    # and from storage, as a cluster keeps its runs: the marker and the provenance travel too
    uri = (tmp_path / "results").as_uri()
    stored = safex("report", uri, "--no-figures", "--out", tmp_path / "st")
    assert stored.code == 0, stored.err
    assert (tmp_path / "st" / "table1.md").read_text() == table

    def made_by(report: Path) -> list[str]:  # the report's lines on which commit and CPU ran it
        return [ln for ln in (report / "report.md").read_text().splitlines() if "commit" in ln]

    assert made_by(tmp_path / "st") == made_by(tmp_path / "rep") != []
    done = safex("train", *short, "--set", "phases=both", "--out", run, "--resume")
    assert done.code == 0, done.err
    assert (run / "done").exists() and not (run / "explored").exists()
    assert json.loads((run / "config.json").read_text())["phases"] == "both"

    def without_wall_s(path: Path) -> bytes:  # the bytes, line ends included, wall_s cut out
        lines = path.read_bytes().split(b"\n")
        wall = lines[0].split(b",").index(b"wall_s")
        return b"\n".join(
            b",".join(c for k, c in enumerate(x.split(b",")) if k != wall) for x in lines
        )

    assert without_wall_s(run / "episodes.csv") == without_wall_s(never / "episodes.csv")
