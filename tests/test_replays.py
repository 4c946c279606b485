"""The replay check (safex report --replays): a run of both phases plays its exploration phase
again, and on the CPU model of the published exploration run it repeats that run's episodes; a
published log that differs, or a run with no published twin, is reported, never dropped."""

from __future__ import annotations

import json
from pathlib import Path

from safex_cli.report.replays import first_difference, text_log
from tests.conftest import one_sentence_error

SHORT = ["--task", "hopper", "--profile", "smoke", "--episodes-per-phase", "4"]


def replay_section(report: Path) -> list[str]:
    lines = (report / "report.md").read_text().splitlines()
    start = lines.index("## The exploration phase played again")
    return lines[start : start + 9]


def test_a_run_of_both_phases_repeats_its_published_exploration_and_a_changed_log_is_named(
    safex, tmp_path
):
    published = tmp_path / "explore" / "hopper" / "sac" / "seed-0"
    assert safex("train", *SHORT, "--set", "phases=explore", "--out", published).code == 0
    pub = safex("report", tmp_path / "explore", "--no-figures", "--keep-runs", "--out",
                tmp_path / "pub")  # fmt: skip
    assert pub.code == 0, pub.err
    runs = tmp_path / "pub" / "runs"
    task = tmp_path / "task" / "hopper" / "sac" / "seed-0"
    assert safex("train", *SHORT, "--out", task).code == 0  # both phases: 8 episodes
    assert len(text_log(task / "episodes.csv")) == 8

    def report(out: str) -> list[str]:
        r = safex("report", tmp_path / "task", "--no-figures", "--replays", runs, "--out",
                  tmp_path / out)  # fmt: skip
        assert r.code == 0, r.err
        return replay_section(tmp_path / out)

    same = report("same")
    row = next(ln for ln in same if ln.startswith("| hopper SAC seed 0 |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1] == cells[2] and "identity not recorded" not in cells[1], row  # this machine
    assert cells[3:] == ["yes", "the same: all 4 exploration episodes"], row
    results = (tmp_path / "same" / "results.md").read_text()
    assert "- the exploration phase played again: 1 of the 1 runs made on their published " in (
        results
    )

    # one cell of the published log changed: the episode and the column are named
    log = runs / "hopper" / "sac" / "seed-0" / "episodes.csv"
    lines = log.read_text().splitlines()
    head = lines[0].split(",")
    row2 = lines[3].split(",")  # episode 2
    row2[head.index("return")] = "1.5"
    lines[3] = ",".join(row2)
    log.write_text("\n".join(lines) + "\n")
    differs = report("differs")
    row = next(ln for ln in differs if ln.startswith("| hopper SAC seed 0 |"))
    assert "| yes | differs from episode 2 of 4: return (1.5 published, " in row, row
    assert differs[-1].endswith(
        "0 of the 1 runs made on their published run's CPU model repeat its episodes; differ: "
        "hopper SAC seed 0"
    ), differs

    # a published run of another seed is no twin: reported, not checked
    cfg = runs / "hopper" / "sac" / "seed-0" / "config.json"
    cfg.write_text(json.dumps({**json.loads(cfg.read_text()), "seed": 1}))
    alone = report("alone")
    assert "| no published run |  | not compared |" in "\n".join(alone), alone
    assert alone[-1].endswith("0 of the 0 runs made on their published run's CPU model repeat "
                              "its episodes; 1 on another CPU model or without a published run "
                              "are compared, not checked"), alone  # fmt: skip

    missing = safex("report", tmp_path / "task", "--no-figures", "--replays", tmp_path / "none")
    one_sentence_error(missing, "--replays", "not a folder of published runs")


def test_two_logs_differ_first_where_a_cell_does_and_the_clock_is_not_compared(tmp_path):
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    a.write_text("episode,length,return,wall_s\n0,10,1.25,0.5\n1,12,2.5,0.9\n2,9,0.75,1.2\n")
    b.write_text("episode,length,return,wall_s\n0,10,1.25,0.7\n1,12,2.5,1.1\n2,9,0.76,1.3\n")
    first, second = text_log(a), text_log(b)
    assert first_difference(first.head(2), second.head(2)) is None  # wall_s alone differs
    diff = first_difference(first, second)
    assert diff is not None and diff.row == 2 and diff.cells == {"return": ("0.75", "0.76")}


def test_the_cpus_of_a_log_are_those_of_the_rounds_that_made_it_a_lost_start_replaced(tmp_path):
    """A round from episode 0 replaces the rounds before it (the run started again: its log is
    the new start's); the episodes before the driver's first round are its segments'."""
    import pandas as pd

    from safex_cli.report.machines import cpus_of
    from safex_cli.report.metrics import Run

    path = tmp_path / "hopper" / "sac" / "seed-5"
    segment = {"from_episode": 0, "cpu": "EPYC (AVX-512)", "commit": "27a9147"}
    run = Run(path, "hopper", "sac", False, 5, 2500, pd.DataFrame(), provenance=[segment])
    old, new = ("EPYC (AVX2)", "family 25"), ("EPYC (AVX-512)", "family 26")

    def rnd(started: str, before: int, after: int, cpu: tuple[str, str]) -> dict[str, str]:
        return {"run": "hopper/sac/seed-5", "started": started, "episodes_before": str(before),
                "episodes_after": str(after), "cpu": cpu[0], "cpu_id": cpu[1]}  # fmt: skip

    lost = [rnd("2026-12-24T23:02", 0, 1315, old), rnd("2026-12-25T00:47", 1315, 1425, old)]
    again = [rnd("2026-12-25T02:00", 0, 1132, new), rnd("2026-12-25T04:30", 1132, 2500, new)]
    assert cpus_of(run, lost + again, tmp_path, 2500) == {new}
    assert cpus_of(run, lost, tmp_path, 2500) == {old}
    assert cpus_of(run, lost, tmp_path, 1000) == {old}
    # rounds recorded from episode 1315 on: the episodes before are the segment's, unidentified
    assert cpus_of(run, lost[1:], tmp_path, 2500) == {old, ("EPYC (AVX-512)", None)}
    assert cpus_of(run, lost[1:], tmp_path, 1315) == {("EPYC (AVX-512)", None)}
    assert cpus_of(run, [], tmp_path, 2500) == {("EPYC (AVX-512)", None)}


def test_one_cpu_model_needs_one_name_and_one_identity_and_says_where_the_name_alone_agrees():
    from safex_cli.report.replays import same_model

    named, known, other = ("EPYC", None), ("EPYC", "family 26"), ("EPYC", "family 25")
    assert same_model({known}, {known}) == "yes"
    assert same_model({known}, {named}) == same_model({known}, {known, named}) == "by name"
    assert same_model({known}, {other}) == same_model({known}, {known, other}) == "no"
    assert same_model({known}, {("Xeon", "family 26")}) == same_model({known}, set()) == "no"
