"""Training scalars: TensorBoard events read back with TensorBoard's own reader, scalars.csv
beside them, one row per --log-every steps, and kill-and-resume with no gap or repeat."""

from __future__ import annotations

import csv
import math
import shutil
import time
from pathlib import Path

import pandas as pd
import pytest
from tensorboard.backend.event_processing import event_accumulator

from safex_cli.scalars import SAC_TAGS, SAFETY_TAGS
from tests.conftest import one_sentence_error
from tests.test_train import kill_and_resume

LOG_EVERY = 50


@pytest.fixture
def args(safex, hopper_demos) -> list[str]:
    pretrain = ["--epochs", "5", "--val-every", "5", "--val-episodes", "2", "--out", "m.pt"]
    assert safex("pretrain", hopper_demos, *pretrain).code == 0
    model = str(Path("m.pt").resolve())
    return [
        "--task", "hopper", "--algo", "l2e", "--safety", "--safety-model", model,
        "--profile", "smoke", "--episodes-per-phase", "8", "--checkpoint-every", "2",
        "--log-every", str(LOG_EVERY), "--set", "l2e.hidden=64",
    ]  # fmt: skip


def table(run: Path) -> list[dict[str, str]]:
    with open(run / "scalars.csv") as f:
        return list(csv.DictReader(f))


def events(run: Path) -> dict[str, list[tuple[int, float]]]:
    acc = event_accumulator.EventAccumulator(str(run / "tb"), size_guidance={"scalars": 0})
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def test_scalars_in_tensorboard_and_csv_then_resume_without_gap(safex, args, tmp_path):
    ref = tmp_path / "ref"
    assert safex("train", *args, "--out", ref).code == 0
    rows = table(ref)
    steps = [int(r["step"]) for r in rows]
    episodes = pd.read_csv(ref / "episodes.csv")
    env_steps = int(episodes.env_steps.iloc[-1])
    assert len(episodes) == 16 and steps == list(range(LOG_EVERY, env_steps + 1, LOG_EVERY))
    explore = ["explore/intrinsic_mean", "explore/intrinsic_std", "explore/disagreement_loss"]
    tags = [*SAC_TAGS, *explore, *SAFETY_TAGS, "charts/SPS"]
    assert list(rows[0]) == ["step", *tags]
    tb = events(ref)
    assert set(tags) <= set(tb) and "charts/episodic_return" in tb
    for tag in tags:
        csv_values = [(int(r["step"]), float(r[tag])) for r in rows if r[tag] != ""]
        assert [s for s, _ in tb[tag]] == [s for s, _ in csv_values], tag
        for (_, a), (_, b) in zip(tb[tag], csv_values, strict=True):
            assert math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-7), (tag, a, b)
    # what the values say: an entropy coefficient that starts at 1 and falls, a loss >= 0
    alphas = [float(r["losses/alpha"]) for r in rows if r["losses/alpha"]]
    assert 0 < alphas[-1] < alphas[0] <= 1.0
    assert all(float(r["losses/critic"]) >= 0 for r in rows if r["losses/critic"])
    # the safety model on the agent's own states: each window's extremes hold the mean
    # prediction of every episode that ended in it (the episode ending on a window's last step
    # is counted at its end, after that step's row), and nothing where none ended
    ends = episodes.env_steps.to_numpy()
    for r in rows:
        step = int(r["step"])
        inside = episodes[(ends >= step - LOG_EVERY) & (ends < step)]
        assert (r["safety/pred_min"] != "") == (len(inside) > 0), step
        if len(inside):
            low, high = float(r["safety/pred_min"]), float(r["safety/pred_max"])
            assert low - 1e-6 <= inside.mean_safety.min() <= inside.mean_safety.max() <= high + 1e-6
        if r["safety/rank_corr"] != "":
            assert -1 <= float(r["safety/rank_corr"]) <= 1
    assert sum(r["safety/rank_corr"] != "" for r in rows) >= len(rows) // 2
    # updates start after the 64 warm-up steps; the intrinsic reward is the exploration phase's
    switch = int(episodes.env_steps[episodes.phase == "explore"].iloc[-1])
    for r in rows:
        step, intrinsic = int(r["step"]), r["explore/intrinsic_mean"] != ""
        assert (r["losses/critic"] != "") == (step > 64)
        if 64 < step <= switch:
            assert intrinsic, step
        if step - LOG_EVERY >= switch:
            assert not intrinsic, step

    run = tmp_path / "killed"

    def sort_the_killed_files_last() -> None:
        # as if the killed run's file were made after the resumed one will be (the same second
        # and a pid that sorts later, or a node whose clock is ahead): it would sort after it
        for path in (run / "tb").glob("events.out.tfevents.*"):
            parts = path.name.split(".")
            parts[3] = str(int(time.time()) + 3600)
            path.rename(path.with_name(".".join(parts)))

    kill_and_resume(safex, args, run, after_rows=9, before_resume=sort_the_killed_files_last)
    untimed = [{k: v for k, v in r.items() if k != "charts/SPS"} for r in rows]
    assert [{k: v for k, v in r.items() if k != "charts/SPS"} for r in table(run)] == untimed
    resumed = events(run)
    for tag in tags[:-1]:  # the purged events leave one value per step, as the uninterrupted
        assert [s for s, _ in resumed[tag]] == [s for s, _ in tb[tag]], tag
        assert [v for _, v in resumed[tag]] == [v for _, v in tb[tag]], tag

    # safex report draws any of them; an unknown tag is refused before anything is written
    results = tmp_path / "results"
    shutil.copytree(ref, results / "hopper" / "l2e+safety" / "seed-0")
    one_sentence_error(safex("report", results, "--scalar", "losses/nope"), "losses/nope")
    one_sentence_error(
        safex("report", results, "--scalar", "losses/critc"), "did you mean 'losses/critic'?"
    )
    assert not (results / "report").exists()
    r = safex("report", results, "--scalar", "losses/critic", "--scalar", "safety/loss")
    assert r.code == 0, r.err
    for name in ("scalar-losses-critic.png", "scalar-safety-loss.png"):
        assert (results / "report" / name).read_bytes()[:4] == b"\x89PNG"
    report_md = (results / "report" / "report.md").read_text()
    assert "scalar-safety-loss.png" in report_md
    assert report_md.startswith(f"# safex report: {results}\n")  # not a figure's name


def test_a_renamed_tag_reads_and_resumes_under_its_new_name(tmp_path):
    """A log begun under Proto's old tag (explore/proto_loss) is resumed under URLB's name
    (explore/repr_loss) with its values, and read under it by the report."""
    from safex_cli.scalars import trim_scalars
    from safex_cli.tags import read_scalars

    path = tmp_path / "scalars.csv"
    path.write_bytes(b"step,explore/proto_loss\r\n10,0.5\r\n20,0.25\r\n30,0.125\r\n")
    assert list(read_scalars(path).columns) == ["step", "explore/repr_loss"]
    trim_scalars(path, 20, ["step", "explore/repr_loss", "charts/SPS"])
    table = read_scalars(path)
    assert list(table.columns) == ["step", "explore/repr_loss", "charts/SPS"]
    assert table["explore/repr_loss"].tolist() == [0.5, 0.25] and table.step.tolist() == [10, 20]
