"""Report on hand-made logs with known numbers; grids through the local pool and a real Ray."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pandas as pd
import pytest
import torch

from safex_cli.algorithms import REGISTRY
from safex_cli.config import PAPER_ALGOS, RNG_SCHEME
from safex_cli.grid import GridSpec, run_grid
from safex_cli.report.cells import cell_page
from safex_cli.report.metrics import find_runs, per_run_table
from safex_cli.report.render import make_report
from safex_cli.report.sequential import FIXED_SAMPLE_NOTE, StoppingRule
from safex_cli.report.stats import exploration_stats
from tests.conftest import one_sentence_error


def _fake_run(
    root: Path,
    algo: str,
    safety: bool,
    seed: int,
    explore: list[int],
    task_lengths: list[int],
    task_returns: list[float],
    done: bool = True,
    rng: str | None = None,
) -> None:
    run = root / "hopper" / (algo + ("+safety" if safety else "")) / f"seed-{seed}"
    run.mkdir(parents=True)
    e = len(explore)
    config = {
        "task": "hopper",
        "env_id": "Hopper-v5",
        "algo": algo,
        "safety": safety,
        "seed": seed,
        "episodes_per_phase": e,
        "warmup_steps": 5000,
    }
    if rng is not None:  # the runs' random-number scheme (RNG_SCHEME: the arms share them)
        config["rng"] = rng
    (run / "config.json").write_text(json.dumps(config))
    rows = []
    for k, length in enumerate(explore + task_lengths):
        phase = "explore" if k < e else "task"
        ret = task_returns[k - e] if phase == "task" else 1.0
        rows.append([k, phase, length, ret, 0.0, 1, 0, 0.0, 0, 0.0])
    pd.DataFrame(
        rows,
        columns=[
            "episode",
            "phase",
            "length",
            "return",
            "intrinsic_return",
            "terminated",
            "truncated",
            "alpha",
            "env_steps",
            "wall_s",
        ],
    ).to_csv(run / "episodes.csv", index=False)
    if done:
        (run / "done").touch()


@pytest.fixture
def fake_results(tmp_path) -> Path:
    root = tmp_path / "exp"
    _fake_run(root, "sac", False, 0, [10, 20], [30, 50], [100.0, 300.0])
    _fake_run(root, "sac", False, 1, [30, 40], [70, 90], [200.0, 150.0])
    _fake_run(root, "sac", True, 0, [20, 40], [60, 60], [400.0, 50.0])
    _fake_run(root, "sac", True, 1, [40, 60], [80, 80], [10.0, 20.0])
    _fake_run(root, "proto", False, 0, [5, 5], [5, 5], [1.0, 2.0], done=False)
    return root


def test_table_numbers_from_known_logs(fake_results):
    report = make_report(fake_results)
    files = report.files
    table = pd.read_csv(files["table_csv"])
    sac = table[(table.algo == "sac") & (~table.safety)].iloc[0]
    # Acc Reward: max task return per seed = 300, 200 -> mean 250, std 70.71
    assert sac.acc_reward_mean == 250.0 and sac.acc_reward_std == pytest.approx(70.7107, 1e-4)
    # Exp. Length: 15 and 35 -> 25; Task Length: 40 and 80 -> 60
    assert sac.exp_length_mean == 25.0 and sac.task_length_mean == 60.0
    assert sac.seeds == 2
    safe = table[(table.algo == "sac") & (table.safety)].iloc[0]
    assert safe.exp_length_mean == 40.0 and safe.acc_reward_mean == 210.0  # (400 + 20) / 2
    md = files["table_md"].read_text()
    assert "| SAC | 250 ± 71 | 25 ± 14 | 60 ± 28 | 2 |" in md
    assert r"$250 \pm 71$" in files["table_tex"].read_text()
    # the unfinished Proto run is named, not counted
    assert any("proto/seed-0: unfinished" in n for n in report.notes)
    assert "unfinished" in files["report"].read_text()


def test_a_run_whose_twin_is_unfinished_is_in_table1_but_waits_out_of_the_comparison(tmp_path):
    """Seeds 0 and 1 have both arms, seed 2 only its plain run (its twin still running): Table 1
    counts all three, the comparison pairs seeds 0 and 1 and says seed 2 waits. An arm of one
    seed prints its mean alone: one run has no spread."""
    root = tmp_path / "exp"
    for seed, plain, safe in (
        (0, [10, 20], [20, 40]),
        (1, [30, 40], [33, 44]),
        (2, [50, 60], None),
    ):
        _fake_run(root, "sac", False, seed, plain, [30], [100.0], rng=RNG_SCHEME)
        if safe is not None:
            _fake_run(root, "sac", True, seed, safe, [30], [100.0], rng=RNG_SCHEME)
    _fake_run(root, "proto", False, 0, [7, 9], [30], [120.0], rng=RNG_SCHEME)
    report = make_report(root, tmp_path / "out", figures=False)
    table = pd.read_csv(report.files["table_csv"]).set_index(["algo", "safety"])
    assert (
        table.loc[("sac", False), "seeds"] == 3
        and table.loc[("sac", False), "exp_length_mean"] == 35
    )
    stats = pd.read_csv(report.files["stats_csv"]).set_index("task")
    assert stats.loc["hopper", "primary"] == "paired" and stats.loc["hopper", "seeds"] == 2
    assert stats.loc["hopper", "exp_length_plain"] == 25  # seeds 0 and 1 only
    # seed 0 doubles, seed 1 gains 10%: the mean log ratio of the two pairs
    assert stats.loc["hopper", "paired_change_pct"] == pytest.approx(100 * (2**0.5 * 1.1**0.5 - 1))
    text = report.files["report"].read_text()
    assert "- hopper: SAC seed 2 waits for its SAC+Ours twin to finish" in text
    assert (
        "| Proto | 120 | 8 | 30 | 1 |" in text
        and "| SAC | 100 ± 0 | 35 ± 20 | 30 ± 0 | 3 |" in text
    )
    assert r"$120$ & $8$ & $30$" in report.files["table_tex"].read_text()
    # a cell's page before its first look: the complete seeds, one seed's length alone
    runs, _ = find_runs(root)
    plain = [r for r in runs if r.algo == "sac" and not r.safety]
    safe = {r.seed: r for r in runs if r.algo == "sac" and r.safety}
    rule = StoppingRule(looks=(3, 5), cells=("sac/hopper",))
    page = cell_page("sac", "hopper", plain, list(safe.values()), None, rule)
    assert "| SAC | 25.0 +- 14.1 |" in page and "(mean over seeds 0-1, per tenth" in page
    page = cell_page("sac", "hopper", plain, [safe[0]], None, rule)
    assert "| SAC | 15.0 (one seed) |" in page and "| SAC+safety | 30.0 (one seed) |" in page
    assert "(seed 0, per tenth" in page and "+- 0.0" not in page


def test_a_run_without_a_column_the_tables_need_is_refused_and_nothing_is_written(
    fake_results, tmp_path
):
    from safex_cli.errors import SafexError

    log = fake_results / "hopper" / "sac" / "seed-1" / "episodes.csv"
    pd.read_csv(log).drop(columns="return").to_csv(log, index=False)
    with pytest.raises(SafexError, match=r"sac/seed-1/episodes\.csv is damaged: it has no column"):
        make_report(fake_results, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_exploration_gain_and_interval(fake_results):
    runs, _ = find_runs(fake_results)
    stats = exploration_stats(per_run_table(runs)).set_index(["algo", "task"])
    for task in ("hopper", "all"):  # one task: the aggregate is that task's
        sac = stats.loc[("sac", task)]
        assert sac.change_pct == pytest.approx(60.0)  # 40 / 25 - 1
        assert sac.ci_low <= 60.0 <= sac.ci_high and sac.ci_low < sac.ci_high
        # with: 30 and 50; without: 15 and 35: 3 of 4 pairs favour the safety model
        assert sac.prob_improvement == pytest.approx(0.75)
        assert sac.seeds == 2 and sac.paper_change_pct == pytest.approx(100 * (386 / 241 - 1))


def test_figures_are_real_images_and_compare_paper(fake_results, tmp_path):
    files = make_report(fake_results, tmp_path / "out", compare_paper=True).files
    for name in ("figure2", "figure3"):
        png = files[name].read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000
        assert files[name].with_suffix(".pdf").read_bytes()[:5] == b"%PDF-"
    assert (
        "| SAC | 250 ± 71 | 25 ± 14 | 60 ± 28 | 2 | 3659 | 241 | 486 |"
        in files["table_md"].read_text()
    )


def test_compare_paper_shows_the_gains_of_the_papers_table(safex, tmp_path):
    root = tmp_path / "exp"
    for algo in ("sac", "proto", "l2e"):
        for safety in (False, True):
            _fake_run(root, algo, safety, 0, [10, 20], [30, 50], [100.0, 300.0])
    assert safex("report", root, "--compare-paper").code == 0
    report = (root / "report" / "report.md").read_text()
    # Table 1 of the paper, averaged per task: SAC +55.4%, Proto +6.0%, L2E +55.1%; the
    # paper's text says +55%, +55% and +6%
    for algo, table, text in (("sac", 55.4, 55.0), ("proto", 6.0, 55.0), ("l2e", 55.1, 6.0)):
        assert f"| {algo} | +{table:.1f}% | +{text:.1f}% |" in report
    assert FIXED_SAMPLE_NOTE not in report  # no rule here: the fixed-sample analysis is the answer


def test_report_bad_input(safex, tmp_path):
    one_sentence_error(safex("report", tmp_path / "none"), "not a folder")
    (tmp_path / "empty").mkdir()
    one_sentence_error(safex("report", tmp_path / "empty"), "no finished run")


SPEC = {"tasks": ["hopper"], "algos": ["sac"], "seeds": [0], "profile": "smoke"}


def _metrics(root: Path) -> pd.DataFrame:
    runs, _ = find_runs(root)
    return per_run_table(runs).sort_values(["algo", "safety", "seed"]).reset_index(drop=True)


@pytest.mark.xdist_group("ray")  # one Ray at a time (conftest.py)
def test_grid_local_then_ray_give_identical_metrics(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    local = run_grid(GridSpec(**SPEC, experiment="local"), workers=2, progress=False)
    assert [r["status"] for r in local] == ["done", "done"]
    ray_results = run_grid(
        GridSpec(**SPEC, experiment="ray"), executor="ray", workers=2, progress=False
    )
    assert [r["status"] for r in ray_results] == ["done", "done"]
    pd.testing.assert_frame_equal(_metrics(Path("results/local")), _metrics(Path("results/ray")))


GRID = [
    "grid",
    "--tasks",
    "hopper",
    "--algos",
    "sac,l2e",
    "--profile",
    "smoke",
    "--experiment",
    "g",
    "--workers",
    "1",
]


def test_grid_resumes_skips_and_reports_failures(safex, tmp_path, monkeypatch):
    r = safex(*GRID)
    assert r.code == 0, r.err
    runs = Path("results/g/hopper")
    finished_log = (runs / "sac/seed-0/episodes.csv").read_text()
    # an interrupted run (no done) resumes; a damaged unfinished run fails; the rest are skipped
    (runs / "sac+safety/seed-0/done").unlink()
    (runs / "l2e/seed-0/done").unlink()
    for name in ("checkpoint.pt", "checkpoint.prev.pt"):  # nothing to fall back on
        (runs / "l2e/seed-0" / name).write_bytes(b"broken")
    r = safex(*GRID)
    assert r.code == 1
    out = [line for line in r.out.splitlines() if "results/g" in line]
    lines = {line.split()[1].rstrip(":"): line for line in out}
    status = {run: line.split()[0] for run, line in lines.items()}
    assert status["results/g/hopper/sac+safety/seed-0"] == "done"
    assert status["results/g/hopper/sac/seed-0"] == "skipped"
    assert status["results/g/hopper/l2e/seed-0"] == "failed"
    # a skipped or failed run played nothing in this grid: no episode count, not a false 0
    assert "episodes" not in lines["results/g/hopper/sac/seed-0"]
    assert "episodes" not in lines["results/g/hopper/l2e/seed-0"]
    assert "(0 episodes)" not in lines["results/g/hopper/sac+safety/seed-0"]
    assert "damaged" in r.out and "1 failed" in r.out
    assert (runs / "sac/seed-0/episodes.csv").read_text() == finished_log
    assert (runs / "l2e+safety/seed-0/done").exists()


def test_grid_spec_from_toml_with_flags_on_top(tmp_path):
    from safex_cli.grid import load_spec, plan

    cfg = tmp_path / "grid.toml"
    cfg.write_text(
        'tasks = ["hopper", "idp"]\nalgos = ["sac", "proto"]\nseeds = [0, 1, 2]\n'
        'profile = "smoke"\nexperiment = "t"\n'
    )
    spec = load_spec(cfg, seeds=[5])
    assert spec.tasks == ["hopper", "idp"] and spec.seeds == [5] and spec.profile == "smoke"
    jobs = plan(spec, {"hopper": "m.pt", "idp": "n.pt"})
    assert len(jobs) == 2 * 2 * 2 * 1  # tasks x algos x {plain, +safety} x seeds
    assert {j["out"] for j in jobs} >= {"results/t/idp/proto+safety/seed-5"}
    assert all((j["safety_model"] is not None) == j["safety"] for j in jobs)


def test_grid_bad_input(safex, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("tasks = [hopper")
    one_sentence_error(safex("grid", "--config", bad), str(bad), "not valid TOML")
    bad.write_text('tasks = ["hopper"]\nworkerz = 3\n')
    one_sentence_error(safex("grid", "--config", bad), "unknown keys: workerz")
    one_sentence_error(safex("grid", "--tasks", "hopper", "--algos", "ppo"), "Unknown algorithm")
    one_sentence_error(
        safex("grid", "--tasks", "hopper", "--executor", "slurm"), "Unknown executor"
    )
    one_sentence_error(safex("grid"), "needs tasks")


def test_dry_run_prices_the_grid_and_runs_nothing(safex, tmp_path):
    # one call, each kind of run calibrated once: the paper's SAC and the methods it did not run
    others = [a for a in REGISTRY if a not in PAPER_ALGOS]  # the registry's, whatever is added
    algos = ",".join(["sac", *others])
    r = safex("grid", "--tasks", "hopper", "--algos", algos, "--seeds", "0,1,2", "--set",
              "buffer_size=1000", "--episodes-per-phase", "3", "--dry-run")  # fmt: skip
    assert r.code == 0, r.err
    text = " ".join(r.out.split())
    assert f"{(1 + len(others)) * 2 * 3} runs" in text, text
    assert "core-hours" in text and "of checkpoints and buffers" in text
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # no results, no demonstrations
    # SAC at the paper's Hopper lengths (241 + 486 steps an episode), 3 episodes per phase, as
    # --episodes-per-phase says; the methods the paper did not run at half the step cap
    assert re.search(rf"│ sac +│ 3 +│ {3 * (241 + 486):,} ", r.out), r.out
    for algo in others:
        assert re.search(rf"│ {algo} +│ 3 +│ {3 * (250 + 250):,} ", r.out), r.out
    # the grid's own settings are priced, --set included: a buffer of 1000 transitions of
    # 4 * (2 * 11 + 3 + 5) + 16 = 136 bytes is 136 kB per running run
    assert "136 kB of replay buffer per running run" in text, text


class ConstantReward(torch.nn.Module):
    """A toy exploration module: every transition is worth 1 (no learning, no metrics)."""

    metrics = ()

    def update(self, batch) -> dict[str, torch.Tensor]:
        return {}

    def reward(self, batch) -> torch.Tensor:
        return torch.ones_like(batch.reward)


def constant_reward(cfg, obs_dim: int, act_dim: int) -> ConstantReward:
    """The toy method's factory, named by its registry entry."""
    return ConstantReward()


def test_a_registered_method_trains_and_gets_its_row(safex, monkeypatch):
    from safex_cli.algorithms import REGISTRY, Algorithm

    toy = Algorithm("toy", "Toy", "C5", "tests.test_report:constant_reward")
    monkeypatch.setitem(REGISTRY, "toy", toy)
    args = ["--task", "hopper", "--profile", "smoke", "--episodes-per-phase", "2"]
    for algo in ("sac", "toy"):
        r = safex("train", "--algo", algo, *args, "--experiment", "e")
        assert r.code == 0, r.err
    log = pd.read_csv("results/e/hopper/toy/seed-0/episodes.csv")
    # the exploration phase's intrinsic return is the toy's reward: 1 per step
    explore = log[log.phase == "explore"]
    assert (explore.intrinsic_return == explore.length).all()
    assert safex("report", "results/e").code == 0
    table = Path("results/e/report/table1.md").read_text()
    assert table.index("| SAC |") < table.index("| Toy |")  # registry order
    assert "| Toy+Ours | — | — | — | 0 |" in table
    assert "| Proto |" not in table  # only the algorithms found in the results
    assert "Toy" in Path("results/e/report/table1.tex").read_text()


def test_keep_runs_publishes_exactly_what_regenerates_the_tables(safex, fake_results, tmp_path):
    published = tmp_path / "published"
    (fake_results / "hopper/sac/seed-0/scalars.csv").write_text("step,safety/rank_corr\n50,0.5\n")
    assert safex("report", fake_results, "--out", published, "--keep-runs").code == 0
    assert sorted(p.name for p in (published / "runs/hopper/sac/seed-0").iterdir()) == [
        "config.json",
        "done",
        "episodes.csv",
        "scalars.csv",
    ]
    assert not (published / "runs/hopper/sac/seed-1/scalars.csv").exists()
    copied = sorted(str(p.parent.relative_to(published / "runs")) for p in published.rglob("done"))
    assert copied == [  # the unfinished Proto run is not published
        "hopper/sac+safety/seed-0",
        "hopper/sac+safety/seed-1",
        "hopper/sac/seed-0",
        "hopper/sac/seed-1",
    ]
    make_report(published / "runs", tmp_path / "again")
    for name in ("table1.md", "exploration_stats.csv", "table1.csv", "runs.csv"):
        assert (tmp_path / "again" / name).read_bytes() == (published / name).read_bytes(), name
    # regenerating a published folder in place reads its runs and copies nothing onto them
    before = (published / "runs" / "hopper" / "sac" / "seed-0" / "episodes.csv").read_bytes()
    assert safex("report", published / "runs", "--out", published, "--keep-runs").code == 0
    assert (published / "runs/hopper/sac/seed-0/episodes.csv").read_bytes() == before


def test_keep_runs_refuses_copies_that_would_mix_with_other_runs(safex, fake_results, tmp_path):
    one_sentence_error(
        safex("report", fake_results, "--out", fake_results / "pub", "--keep-runs"),
        "read them as more runs",
    )
    assert not (fake_results / "pub").exists()  # refused before anything is written
    stray = tmp_path / "pub" / "runs" / "walker2d" / "sac" / "seed-9"
    stray.mkdir(parents=True)
    (stray / "config.json").write_text("{}")
    one_sentence_error(
        safex("report", fake_results, "--out", tmp_path / "pub", "--keep-runs"),
        "already holds 1 run(s)",
        "seed-9",
    )
    assert sorted(p.name for p in (tmp_path / "pub").iterdir()) == ["runs"]


def test_every_published_experiment_regenerates_from_its_committed_runs(tmp_path, monkeypatch):
    """Each published folder's regenerate.sh, run from its committed runs into a fresh folder,
    gives its tables byte for byte. The figures are images and are not compared: the lines run
    with --no-figures, which writes no image and the same tables, in a fraction of the time."""
    import shlex
    import sys

    from safex_cli import cli

    root = Path(__file__).parents[1]
    scripts = sorted((root / "docs" / "results").rglob("regenerate.sh"))
    assert any(s.parent.name == "medium" for s in scripts)
    monkeypatch.chdir(root)
    compared = 0
    for script in scripts:
        commands = [ln for ln in script.read_text().splitlines() if ln.startswith("safex ")]
        assert commands, script
        # `safex page` fills a page's blocks from these files: tests/test_pages.py checks them
        commands = [ln for ln in commands if not ln.startswith("safex page ")]
        for k, line in enumerate(commands):
            args = shlex.split(line)[1:]
            published = Path(args[args.index("--out") + 1])
            fresh = tmp_path / f"{script.parent.name}-{k}"
            args[args.index("--out") + 1] = str(fresh)
            monkeypatch.setattr(sys, "argv", ["safex", *args, "--no-figures"])
            try:
                cli.main()
            except SystemExit as stop:
                assert stop.code in (0, None), line
            pages = sorted(p.relative_to(fresh).as_posix() for p in fresh.glob("cells/*.md"))
            for name in ("table1.md", "exploration_stats.csv", "comparison.md", "comparison.csv",
                         "results.md", "sittings.md", *pages):  # fmt: skip
                if (fresh / name).exists():
                    assert _text(fresh / name) == _text(published / name), (line, name)
                    compared += 1
            assert not list(fresh.glob("*.png")), line
    assert compared >= 2


def _text(path: Path) -> list[str]:
    """A table's lines, less the links to figures (a --no-figures render has none) and the
    blank lines around them."""
    return [ln for ln in path.read_text().splitlines() if ln.strip() and not ln.startswith("![")]


def test_a_grid_never_reuses_demonstrations_made_another_way(hopper_demos, tmp_path):
    from safex_cli.errors import SafexError
    from safex_cli.grid import prepare_tasks

    (tmp_path / "demos").mkdir()
    (tmp_path / "demos" / "hopper.h5").write_bytes(hopper_demos.read_bytes())
    for setting, message in (
        ({"env_kwargs.healthy_reward": 0}, "with its default arguments, but the grid runs it"),
        ({"shaping.terminal_label": "formula"}, "labels its final observations 'zero'"),
    ):
        spec = GridSpec(["hopper"], ["sac"], profile="smoke", demos_dir=str(tmp_path / "demos"))
        spec.set = setting
        with pytest.raises(SafexError, match=message):
            prepare_tasks(spec, progress=False)
    assert sorted(p.name for p in (tmp_path / "demos").iterdir()) == ["hopper.h5"]


def test_a_grid_makes_no_new_demonstrations_where_an_experiment_committed_their_digests(
    hopper_demos, tmp_path
):
    """A demos_dir whose SHA256SUMS names the task's file: the grid refuses, in one sentence
    naming --models-dir, to record or pretrain where that file is missing or another; the named
    file itself is used as before."""
    import hashlib

    from safex_cli.errors import SafexError
    from safex_cli.grid import prepare_tasks

    demos = tmp_path / "demos"
    demos.mkdir()
    digest = hashlib.sha256(hopper_demos.read_bytes()).hexdigest()
    (demos / "SHA256SUMS").write_text(f"{digest}  hopper.h5\n")
    spec = GridSpec(["hopper"], ["sac"], profile="smoke", demos_dir=str(demos))
    with pytest.raises(SafexError, match=r"hopper\.h5 is missing .*SHA256SUMS names.*--models-dir"):
        prepare_tasks(spec, progress=False)
    assert sorted(p.name for p in demos.iterdir()) == ["SHA256SUMS"]  # nothing recorded
    (demos / "hopper.h5").write_bytes(hopper_demos.read_bytes() + b"another file")
    with pytest.raises(SafexError, match=r"hopper\.h5 is not the file .*SHA256SUMS names"):
        prepare_tasks(spec, progress=False)


def test_the_iqm_of_lengths_is_on_each_tasks_own_step_cap(fake_results):
    """A task with its own cap (InvertedPendulum-v5 keeps its registered 1000 steps): its IQM
    of lengths is over that cap, not over the paper's 500."""
    for cfg_path in fake_results.rglob("config.json"):
        cfg = json.loads(cfg_path.read_text())
        cfg.update(task="InvertedPendulum-v5", env_id="InvertedPendulum-v5")
        cfg_path.write_text(json.dumps(cfg))
    runs, _ = find_runs(fake_results)
    assert {r.cap for r in runs} == {1000}
    stats = exploration_stats(per_run_table(runs)).set_index(["algo", "task"])
    row = stats.loc[("sac", "InvertedPendulum-v5")]
    assert row.iqm_plain == pytest.approx(25 / 1000) and row.iqm_safety == pytest.approx(40 / 1000)


def test_an_added_task_runs_on_its_own_cap_and_is_reported_on_it(safex, monkeypatch):
    """docs/extending.md's task checklist, followed: one TaskSpec entry (InvertedPendulum with
    a cap of 6 steps, not its registered 1000) caps the episodes, sets the label constant C and
    the cap the report scales the IQM by (runs.csv), and the report shows the task after the
    paper's four."""
    from safex_cli.tasks import TASKS, TaskSpec

    monkeypatch.setitem(TASKS, "ipend", TaskSpec("InvertedPendulum-v5", 6))
    args = ["--profile", "smoke", "--episodes-per-phase", "4", "--experiment", "e"]
    for task in ("ipend", "hopper"):
        assert safex("train", "--task", task, *args).code == 0
    log = pd.read_csv("results/e/ipend/sac/seed-0/episodes.csv")
    assert log.length.max() == 6 and log.truncated.any() and log.terminated.any()
    assert safex("report", "results/e").code == 0
    runs = pd.read_csv("results/e/report/runs.csv").set_index("task")
    assert runs.cap.to_dict() == {"hopper": 500, "ipend": 6}
    table = Path("results/e/report/table1.md").read_text()
    assert table.index("hopper") < table.index("ipend")
    from safex_cli.safety.labels import default_c

    assert default_c("InvertedPendulum-v5") == 6.0  # the labels' C of its demonstrations
    from safex_cli.config import PAPER_TASKS

    # `safex reproduce` keeps to the paper's tasks: an entry is outside them unless it says so
    assert [name for name, spec in TASKS.items() if spec.paper] == list(PAPER_TASKS)


def test_arms_that_both_play_every_episode_to_the_cap_are_said_degenerate(tmp_path):
    root = tmp_path / "exp"
    for seed in (0, 1):
        for safety in (False, True):
            _fake_run(root, "sac", safety, seed, [500, 500], [500], [1.0], rng="streams")
    text = make_report(root, tmp_path / "out", figures=False).files["report"].read_text()
    assert "every exploration episode of both arms reached the step cap of 500" in text
    plain = make_report(fake_results_root(tmp_path), tmp_path / "o2", figures=False)
    assert "reached the step cap" not in plain.files["report"].read_text()


def fake_results_root(tmp_path: Path) -> Path:
    root = tmp_path / "lengths"
    _fake_run(root, "sac", False, 0, [10, 20], [30], [1.0], rng="streams")
    _fake_run(root, "sac", True, 0, [20, 40], [30], [1.0], rng="streams")
    return root
