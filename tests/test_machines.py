"""Which machine made each run: the driver's rounds file (a real process, real folders), the
report's list of seeds whose arms ran on other CPUs or machines, and the generated sitting log
with the cost of lost checkpoints."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from safex_cli.errors import SafexError
from safex_cli.machine import cpu_identity, machine_id
from safex_cli.report.metrics import find_runs
from safex_cli.report.render import make_report
from safex_cli.rounds import COLUMNS, read_rounds
from tests.test_report import _fake_run


def _segment(started: str, machine: str | None, cpu: str = "AMD EPYC (AVX2), 2 cores", **more):
    seg = {"from_episode": 0, "started": started, "commit": "c" * 40, "cpu": cpu, **more}
    if machine is not None:
        seg["machine"] = machine
    return seg


def _provenance(run: Path, *segments: dict) -> None:
    (run / "provenance.json").write_text(json.dumps({"segments": list(segments)}))


def _pair(root: Path, seed: int) -> tuple[Path, Path]:
    for safety in (False, True):
        _fake_run(root, "sac", safety, seed, [10, 20 + 5 * safety], [30], [1.0], rng="streams")
    base = root / "hopper"
    return base / "sac" / f"seed-{seed}", base / "sac+safety" / f"seed-{seed}"


def test_the_report_names_each_seed_whose_arms_ran_on_other_machines_or_cpus(tmp_path):
    """Seed 0: one machine; seed 1: two boots of one CPU model; seed 2: two CPU models; seed 3:
    made before machines were recorded. Each is listed for what it is, and nothing is guessed."""
    root = tmp_path / "exp"
    plain, safe = _pair(root, 0)
    _provenance(plain, _segment("2026-12-24T01:00:00Z", "boot-a"))
    _provenance(safe, _segment("2026-12-24T01:00:00Z", "boot-a"))
    plain, safe = _pair(root, 1)
    _provenance(plain, _segment("2026-12-24T01:00:00Z", "boot-a"))
    _provenance(safe, _segment("2026-12-24T01:00:00Z", "boot-b"))
    plain, safe = _pair(root, 2)
    _provenance(plain, _segment("2026-12-24T01:00:00Z", "boot-a"))
    _provenance(safe, _segment("2026-12-24T01:00:00Z", "boot-a", cpu="AMD EPYC (AVX-512), 2 cores"))
    plain, safe = _pair(root, 3)
    _provenance(plain, _segment("2026-12-22T01:00:00Z", None))
    _provenance(safe, _segment("2026-12-24T01:00:00Z", None))
    files = make_report(root, tmp_path / "rep", figures=False).files
    lines = files["report"].read_text().splitlines()
    cpus = next(ln for ln in lines if ln.startswith("- arms of one seed on different CPU"))
    machines = next(ln for ln in lines if "different machines" in ln)
    page = files["results"].read_text().splitlines()  # the page repeats both findings
    assert cpus in page and machines in page, page
    assert cpus.endswith(": hopper sac seed 2"), cpus
    assert ": hopper sac seed 1;" in machines and "seed 0" not in machines, machines
    assert "; the machines of 1 seed are not recorded" in machines, machines
    assert "seed 3" not in machines  # unknown is said as unknown, not as different


def test_the_driver_records_each_round_and_the_sitting_log_reads_it(tmp_path):
    """`python -m safex_cli.rounds`, as run.sh calls it, before and after a round: a row for each
    run the round advanced or began, with this machine's CPU identity and boot; the report's
    sitting log shows it beside the runs' own segments, and names that machine for the pair."""
    root = tmp_path / "exp"
    plain, safe = _pair(root, 0)
    log = plain / "episodes.csv"
    kept = log.read_text().splitlines()
    log.write_text("\n".join(kept[:2]) + "\n")  # one episode when the round starts
    before = tmp_path / "before.json"
    cmd = [sys.executable, "-m", "safex_cli.rounds"]
    counted = subprocess.run([*cmd, "count", str(root)], capture_output=True, text=True, check=True)
    before.write_text(counted.stdout)
    assert json.loads(counted.stdout) == {"hopper/sac/seed-0": 1, "hopper/sac+safety/seed-0": 3}
    log.write_text("\n".join(kept) + "\n")  # the round played the rest
    for run in (plain, safe):
        _provenance(run, _segment("2026-12-24T23:02:53Z", None))
    rounds = root / "rounds.csv"
    args = ["--before", str(before), "--started", "2026-12-24T23:02:53Z", "--commit", "27a9147"]
    done = subprocess.run([*cmd, "record", str(root), *args, "--out", str(rounds)],
                          capture_output=True, text=True)  # fmt: skip
    assert done.returncode == 0, done.stderr
    rows = read_rounds(root)
    assert [(r["run"], r["episodes_before"], r["episodes_after"]) for r in rows] == [
        ("hopper/sac/seed-0", "1", "3")
    ]  # the +safety run did not move: no row
    ident = cpu_identity()
    assert rows[0]["machine"] == machine_id() and f"family {ident['family']}" in rows[0]["cpu_id"]
    report = make_report(root, tmp_path / "rep", figures=False, keep_runs=True)
    sittings = report.files["sittings"].read_text()
    assert f"| hopper/sac/seed-0 | 2026-12-24T23:02:53Z | {rows[0]['stopped']} | 1-3 |" in sittings
    assert "| the driver |" in sittings and "| the run |" in sittings
    assert (tmp_path / "rep" / "runs" / "rounds.csv").read_bytes() == rounds.read_bytes()


def test_a_damaged_rounds_or_lost_file_is_refused_in_one_sentence(tmp_path):
    root = tmp_path / "exp"
    _pair(root, 0)
    (root / "rounds.csv").write_text("run,started\nx,y\n")
    with pytest.raises(SafexError, match=r"rounds.csv: its columns are not run, started, stopped"):
        read_rounds(root)
    (root / "rounds.csv").write_text(",".join(COLUMNS) + "\nhopper/sac/seed-0,a,b,one,2,c,d,e,f\n")
    with pytest.raises(SafexError, match="line 2's episode counts are not whole numbers"):
        make_report(root, tmp_path / "rep", figures=False)
    (root / "rounds.csv").unlink()
    (root / "lost.csv").write_text("run,episodes_lost,noted\nhopper/sac/seed-0,many,today\n")
    with pytest.raises(SafexError, match=r"lost\.csv: line 2 lacks a whole number of episodes"):
        make_report(root, tmp_path / "rep", figures=False)


def test_a_lost_checkpoint_costs_the_runs_own_clock_to_that_episode(tmp_path):
    root = tmp_path / "exp"
    plain, _ = _pair(root, 0)
    lines = plain.joinpath("episodes.csv").read_text().splitlines()
    head = lines[0].split(",")
    at = head.index("wall_s")
    rows = [ln.split(",") for ln in lines[1:]]
    for k, row in enumerate(rows):
        row[at] = str(3600.0 * (k + 1))  # an hour an episode
    plain.joinpath("episodes.csv").write_text("\n".join([lines[0], *map(",".join, rows)]) + "\n")
    (root / "lost.csv").write_text(
        "run,episodes_lost,noted\nhopper/sac/seed-0,2,found lost today\n"
        "hopper/sac/seed-9,5,not published\nhopper/sac+safety/seed-0,,found lost today\n"
    )
    sittings = make_report(root, tmp_path / "rep", figures=False).files["sittings"].read_text()
    assert "- hopper/sac/seed-0: 2 episodes lost (found lost today), 2.00 core-hours" in sittings
    assert "seed-9: 5 episodes lost (not published), its cost is computed once" in sittings
    assert "hopper/sac+safety/seed-0: lost (found lost today), its episodes not counted" in sittings
    assert "In all 3 runs started again, 2.00 core-hours" in sittings


def test_a_cell_page_says_how_often_the_shaping_used_predictions_above_the_labels(tmp_path):
    """blocks() with the model's largest training label: the share of a block's logged windows
    whose largest prediction exceeds it; a window that logged none is not counted."""
    from safex_cli.report.cells import blocks

    root = tmp_path / "exp"
    _, safe = _pair(root, 0)
    (safe / "scalars.csv").write_text(
        "step,safety/pred_max\n100,0.1\n200,0.5\n300,\n400,0.9\n"
    )  # the fixture's 3 episodes end at step 0: widen them so every window falls in one block
    log = safe / "episodes.csv"
    lines = log.read_text().splitlines()
    head = lines[0].split(",")
    rows = [ln.split(",") for ln in lines[1:]]
    for k, row in enumerate(rows):
        row[head.index("env_steps")] = str(500 * (k + 1))
        row[head.index("alpha")] = "1.0"
    log.write_text("\n".join([lines[0], *map(",".join, rows)]) + "\n")
    (run,) = [r for r in find_runs(root)[0] if r.safety]
    table = blocks(run, label_max=0.3)
    assert table.above.iloc[0] == pytest.approx(2 / 3)  # 0.5 and 0.9 of 0.1, 0.5, 0.9
    assert "above" not in blocks(run)  # no model: no such column
