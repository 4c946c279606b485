"""The stopping rule (docs/statistics.md): checked by simulation under its own stopping, against
the naive rule that pays nothing for looking several times, and against a fixed design."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from safex_cli.errors import SafexError
from safex_cli.report.sequential import (
    CHANGE,
    DECISIONS,
    EQUIVALENT,
    PAPER_EXCLUDED,
    UNDECIDED,
    StoppingRule,
    look_at,
    next_seeds,
    simulate,
)
from tests.conftest import one_sentence_error

EXPERIMENTS = 5000
RULE = StoppingRule((3, 5, 8), ("sac/humanoid", "sac/idp", "sac/hopper"), margin_pct=10)


def mc_se(p: float, n: int = EXPERIMENTS) -> float:
    return math.sqrt(p * (1 - p) / n)


def arm_ratios(rng, mu: float, cv: float, rho: float, skewed: bool, cells: int = 3) -> np.ndarray:
    """Per-seed log ratios of simulated exploration lengths: each arm's length ``100 (1 + cv g)``
    (skewed: g a standardised gamma of shape 2, skewness 1.4) or ``100 exp(cv g)`` (normal g),
    the arms' g correlated ``rho`` through a shared part, the +safety arm scaled by ``e^mu``."""
    shape = (EXPERIMENTS, cells, RULE.looks[-1])

    def draw():
        return (
            (rng.gamma(2.0, 1.0, shape) - 2) / math.sqrt(2)
            if skewed
            else rng.standard_normal(shape)
        )

    shared = draw()
    g1, g2 = (math.sqrt(rho) * shared + math.sqrt(1 - rho) * draw() for _ in range(2))
    if skewed:
        plain, safe = 100 * (1 + cv * g1), 100 * math.exp(mu) * (1 + cv * g2)
    else:
        plain, safe = 100 * np.exp(cv * g1), 100 * math.exp(mu) * np.exp(cv * g2)
    return np.log(safe) - np.log(plain)  # E = mu: the arms' noise is alike


def naive(d: np.ndarray, level: float = 0.95) -> np.ndarray:
    """The naive rule: a fixed-sample interval at ``level`` at every look, stopping as the rule
    does; whether each cell ends claiming a change (experiments, cells)."""
    claimed = np.zeros(d.shape[:2], dtype=bool)
    open_ = np.ones(d.shape[:2], dtype=bool)
    for n in RULE.looks:
        x = d[:, :, :n]
        mean, se = x.mean(-1), x.std(-1, ddof=1) / math.sqrt(n)
        half = stats.t.ppf(0.5 + level / 2, n - 1) * se
        change = (mean - half > 0) | (mean + half < 0)
        equivalent = (mean - half >= math.log(0.9)) & (mean + half <= math.log(1.1))
        claimed |= open_ & change
        open_ &= ~(change | equivalent)
    return claimed


def test_the_look_level_gives_each_cell_its_share_of_the_error():
    """On fresh simulated experiments (another seed than the calibration's), some look's
    interval misses the truth with probability cell_alpha, for normal ratios of any scale."""
    rng = np.random.default_rng(7)
    n = 200_000
    d = 3.0 + 0.02 * rng.standard_normal((n, RULE.looks[-1]))  # any mean and spread
    missed = np.zeros(n, dtype=bool)
    for k in RULE.looks:
        x = d[:, :k]
        half = RULE.critical(k) * x.std(1, ddof=1) / math.sqrt(k)
        missed |= np.abs(x.mean(1) - 3.0) > half
    assert abs(missed.mean() - RULE.cell_alpha) < 3 * mc_se(RULE.cell_alpha, n)
    assert RULE.cell_alpha == pytest.approx(0.05 / 3)
    # an early look pays most: t at 2 degrees of freedom
    assert RULE.critical(3) > RULE.critical(5) > RULE.critical(8) > stats.t.ppf(0.975, 7)


@pytest.mark.parametrize(
    "cv, rho, skewed",
    [(0.26, 0.9, False), (0.26, 0.4, True), (0.26, 0.9, True), (0.04, 0.9, True)],
    ids=["normal, r 0.9", "skewed, r 0.4", "skewed, r 0.9", "skewed, small cv"],
)
def test_family_wise_error_and_coverage_hold_under_the_rules_own_stopping(cv, rho, skewed):
    """No change in any of the three cells: the family-wise chance of claiming one is at most
    5% (+ 3 Monte Carlo SE), and every cell's last interval covers the truth at least 95% of the
    time (- 3 SE), simultaneously; a true change of +20% in one cell is covered too. The naive
    rule (a 95% interval at every look) claims a change far more often."""
    rng = np.random.default_rng(11)
    d = arm_ratios(rng, 0.0, cv, rho, skewed)
    sim = simulate(RULE, d)
    fwer = (sim.decision == DECISIONS.index(CHANGE)).any(axis=1).mean()
    assert fwer <= 0.05 + 3 * mc_se(0.05), fwer
    covered = ((sim.low <= 0) & (sim.high >= 0)).all(axis=1).mean()
    assert covered >= 0.95 - 3 * mc_se(0.05), covered
    naive_fwer = naive(d).any(axis=1).mean()
    assert naive_fwer > 0.05 + 3 * mc_se(0.05) and naive_fwer > 3 * fwer, (naive_fwer, fwer)
    d[:, 2] = arm_ratios(rng, math.log(1.2), cv, rho, skewed, cells=1)[:, 0]
    sim = simulate(RULE, d, [None, None, 60.0])
    truth = np.array([0.0, 0.0, math.log(1.2)])
    covered = ((sim.low <= truth) & (truth <= sim.high)).all(axis=1).mean()
    assert covered >= 0.95 - 3 * mc_se(0.05), covered


def test_the_rule_uses_fewer_seeds_than_a_fixed_design_of_the_same_power():
    """A Hopper-like cell (per-seed log ratios of spread 0.13, a true +10%, the paper's +60%):
    the rule decides as often as a fixed design of 7 seeds at the same level, on 5.4 seeds on
    average; with the spread of Humanoid's cells (0.01) it decides on the first look's 3."""
    rng = np.random.default_rng(5)
    d = math.log(1.1) + 0.13 * rng.standard_normal((EXPERIMENTS, 3, 8))
    sim = simulate(RULE, d, [60.0] * 3)
    decided = (sim.decision != DECISIONS.index(UNDECIDED)).mean()

    def fixed_design(n: int) -> float:  # the share of cells a fixed n decides, same level
        x = (
            d[:, :, :n]
            if n <= 8
            else math.log(1.1) + 0.13 * rng.standard_normal((EXPERIMENTS, 3, n))
        )
        mean, se = x.mean(-1), x.std(-1, ddof=1) / math.sqrt(n)
        half = stats.t.ppf(1 - RULE.cell_alpha / 2, n - 1) * se
        low, high = mean - half, mean + half
        return ((low > 0) | (high < 0) | (high < math.log(1.6))
                | ((low >= math.log(0.9)) & (high <= math.log(1.1)))).mean()  # fmt: skip

    same_power = next(n for n in range(3, 40) if fixed_design(n) >= decided)
    assert sim.seeds.mean() < same_power - 1, (sim.seeds.mean(), same_power)
    tiny = simulate(RULE, 0.01 * rng.standard_normal((EXPERIMENTS, 3, 8)), [104.0] * 3)
    assert (tiny.seeds == 3).mean() > 0.99 and (tiny.decision != 3).all()


def test_a_look_uses_seeds_0_to_n_minus_1_and_says_what_it_ignores_or_awaits():
    rng = np.random.default_rng(3)
    plain = {s: float(v) for s, v in enumerate(rng.normal(100, 5, 7))}
    safe = {s: v * float(np.exp(rng.normal(0.0, 0.01))) for s, v in plain.items()}
    assert look_at(RULE, "sac/humanoid", {0: 1.0, 1: 2.0}, {0: 1.0, 1: 2.0}) is None
    assert next_seeds(RULE, None) == 3
    look = look_at(RULE, "sac/humanoid", plain, safe, paper_pct=104.2)
    assert look.n == 5 and "seeds 5, 6 ignored: beyond the look at 5" in look.note
    assert "missing" not in look.note  # nothing awaited: seeds 0-6 all there
    four = range(4)  # one seed past the look at 3
    plain4, safe4 = ({s: arm[s] for s in four} for arm in (plain, safe))
    one_more = look_at(RULE, "sac/humanoid", plain4, safe4)
    assert one_more.n == 3 and one_more.note == "seed 3 ignored: beyond the look at 3"
    del safe[3]  # a failed or missing run below the look: the look before it, awaiting it
    held = look_at(RULE, "sac/humanoid", plain, safe)
    assert held.n == 3 and "seed 3 missing in an arm: the next look waits for it" in held.note
    with pytest.raises(SafexError, match="not one of the rule's declared cells"):
        look_at(RULE, "ppo/hopper", plain, safe)


def test_look_at_and_simulate_decide_alike():
    rng = np.random.default_rng(9)
    for _ in range(40):
        mu, sd = rng.choice([0.0, 0.05, 0.3]), rng.choice([0.01, 0.05, 0.2])
        d = mu + sd * rng.standard_normal(8)
        sim = simulate(RULE, d.reshape(1, 1, 8), [60.0])
        n = int(sim.seeds[0, 0])
        plain = {s: 100.0 for s in range(n)}
        safe = {s: 100.0 * math.exp(d[s]) for s in range(n)}
        look = look_at(RULE, "sac/hopper", plain, safe, paper_pct=60.0)
        assert look.n == n and look.decision == DECISIONS[sim.decision[0, 0]]
        assert look.low == pytest.approx(sim.low[0, 0]) and look.high == pytest.approx(
            sim.high[0, 0]
        )
        assert (next_seeds(RULE, look) is None) == (look.decision != UNDECIDED or n == 8)


def test_decisions_in_their_order():
    from safex_cli.report.sequential import decide

    assert decide(0.01, 0.05, 10, 60) == CHANGE  # excludes 0, though inside the margin too
    assert decide(-0.05, 0.05, 10, 60) == EQUIVALENT
    assert decide(-0.3, 0.3, 10, 60) == PAPER_EXCLUDED  # +35% < +60%
    assert decide(-0.3, 0.3, 10, -3) == UNDECIDED  # the paper's change is not positive
    assert decide(-0.3, 0.6, 10, 60) == UNDECIDED


@pytest.mark.parametrize(
    "kwargs, says",
    [
        ({"looks": (3, 3)}, "increasing"),
        ({"looks": (1, 3)}, "at least 2"),
        ({"cells": ()}, "declares its cells"),
        ({"margin_pct": 0}, "margin"),
    ],
)
def test_a_rule_that_cannot_work_is_refused(kwargs, says):
    args = {"looks": (3, 5, 8), "cells": ("a",), **kwargs}
    with pytest.raises(SafexError, match=says):
        StoppingRule(**args)


def test_a_grid_in_rounds_runs_the_undecided_cells_until_none_is_left(safex, tmp_path):
    """A real smoke grid of two cells in rounds of 2 and 3 seeds: the first call runs the first
    look's seeds of both; the next, only the undecided cells' next seeds; once every cell is
    decided or at its last look, a call runs nothing and says so, and calling again changes
    nothing. Another rule for the same experiment is refused; the report gives the decisions."""
    from safex_cli.report.metrics import find_runs, per_run_table
    from safex_cli.report.sequential import (
        FIXED_SAMPLE_HEADING,
        FIXED_SAMPLE_NOTE,
        cell_looks,
        read_rule,
    )
    from safex_cli.report.stats import paper_change

    (tmp_path / "grid.toml").write_text(
        'tasks = ["idp"]\nalgos = ["sac", "proto"]\nprofile = "smoke"\nexperiment = "r"\n'
        "looks = [2, 3]\nmargin_pct = 99.0\n"
    )
    grid = ["grid", "--config", "grid.toml", "--workers", "1"]
    folder = tmp_path / "results" / "r"

    def seeds_run() -> dict[tuple[str, bool], set[int]]:
        runs, _ = find_runs(folder)
        out: dict = {}
        for r in runs:
            out.setdefault((r.algo, r.safety), set()).add(r.seed)
        return out

    first = safex(*grid)
    assert first.code == 0, first.err
    assert "no complete look yet; runs seeds 0-1" in " ".join(first.err.split())
    assert seeds_run() == {(a, s): {0, 1} for a in ("sac", "proto") for s in (False, True)}
    rule = read_rule(folder)
    assert rule.looks == (2, 3) and rule.cells == ("sac/idp", "proto/idp")
    looks = cell_looks(rule, per_run_table(find_runs(folder)[0]), paper_change)
    second = safex(*grid)
    assert second.code == 0, second.err
    for cell, look in looks.items():  # decided cells stay at 2 seeds, undecided go to 3
        algo = cell.split("/")[0]
        wanted = {0, 1} if look.decision != "undecided" else {0, 1, 2}
        assert seeds_run()[(algo, False)] == seeds_run()[(algo, True)] == wanted, (cell, look)
    for _ in range(2):  # every cell decided or at its last look: nothing, said so, twice
        before = seeds_run()
        again = safex(*grid)
        assert again.code == 0 and "this round runs nothing" in again.err, again.err
        assert seeds_run() == before
    changed = safex("grid", "--config", "grid.toml", "--rounds", "2,4", "--workers", "1")
    one_sentence_error(changed, "rule.json", "a rule is not changed once its rounds have begun")
    assert safex("grid", "--config", "grid.toml", "--dry-run").out.count("nothing to run") == 1
    report = safex("report", folder, "--out", "rep")
    assert report.code == 0, report.err
    text = (tmp_path / "rep" / "report.md").read_text()
    final = cell_looks(rule, per_run_table(find_runs(folder)[0]), paper_change)
    for cell, look in final.items():
        assert f"| {cell} | {look.n} | {look.said}" in text
        page = (tmp_path / "rep" / "cells" / f"{cell.replace('/', '-')}.md").read_text()
        assert f"**{look.said}** at the look of {look.n} seeds per arm" in page, page
        if look.decision == "equivalent":  # a margin of 99% holds the paper's +51% or 0%
            assert "it does not exclude the paper's change" in look.said, look.said
        assert "identical in both arms on every seed" in page  # the warm-up's episodes
        assert page.count("\n| 0-") == 1  # the first tenth of the exploration phase
    assert "one pretrained safety model" in text and (tmp_path / "rep" / "effects.png").is_file()
    # the fixed-sample section says it is secondary, between its heading and the rule's section
    heading, decisions = FIXED_SAMPLE_HEADING, "## Decisions by the"
    assert text.index(heading) < text.index(FIXED_SAMPLE_NOTE) < text.index(decisions)
    section = text[text.index(heading) : text.index(decisions)]  # numbers, and no finding
    assert not any(w in section for w in ("lengthens", "shortens", "no detectable")), section
    assert "secondary: it decides nothing" in section, section


def test_a_grid_file_declares_its_cells_and_their_order(safex, tmp_path):
    """`cells` declares the family (not tasks x algos) and the order runs start in: cell by cell,
    a seed's two arms side by side; a file that also names tasks or algos, a cell given twice or
    one that is not 'algo/task' is refused in one sentence."""
    from safex_cli.grid import load_spec, plan

    grid = tmp_path / "grid.toml"
    grid.write_text(
        'cells = ["sac/humanoid", "sac/InvertedDoublePendulum-v5", "l2e/walker2d"]\n'
        'profile = "smoke"\nexperiment = "c"\nlooks = [2, 3]\n'
    )
    spec = load_spec(grid)
    assert spec.tasks == ["humanoid", "idp", "walker2d"] and spec.algos == ["sac", "l2e"]
    assert spec.rule.cells == ("sac/humanoid", "sac/idp", "l2e/walker2d")
    jobs = plan(spec, dict.fromkeys(spec.tasks, "m.pt"))
    order = [(j["algo"], j["task"], j["seed"], j["safety"]) for j in jobs]
    assert order[:4] == [
        ("sac", "humanoid", 0, False), ("sac", "humanoid", 0, True),
        ("sac", "humanoid", 1, False), ("sac", "humanoid", 1, True),
    ]  # fmt: skip
    assert [(a, t) for a, t, _, _ in order[::4]] == [
        ("sac", "humanoid"),
        ("sac", "idp"),
        ("l2e", "walker2d"),
    ]  # the product's l2e/humanoid, sac/walker2d... are not planned
    assert len(jobs) == 3 * 2 * 2
    dry = safex("grid", "--config", grid, "--tasks", "hopper", "--dry-run")
    one_sentence_error(dry, str(grid), "declares its cells")
    for cells, says in (('["sac/hopper", "sac/Hopper-v5"]', "a cell twice"),
                        ('["sac-hopper"]', "is not 'algo/task'"),
                        ('["ppo/hopper"]', "Unknown algorithm")):  # fmt: skip
        grid.write_text(f'cells = {cells}\nprofile = "smoke"\n')
        one_sentence_error(safex("grid", "--config", grid, "--dry-run"), says)


def test_an_exploration_only_grid_is_priced_on_its_plain_arms_measured_length(safex, tmp_path):
    """phases = explore prices E x Exp. Length, from the paper's lengths until the plain arm
    has run, then from the plain arm's measured length for both arms (never the +safety
    arm's); a run that finished its exploration phase is not priced again."""
    from safex_cli.cost import grid_cost
    from safex_cli.grid import load_spec
    from safex_cli.report.paper import PAPER_TABLE1

    grid = tmp_path / "grid.toml"
    grid.write_text(
        'tasks = ["hopper"]\nalgos = ["sac"]\nprofile = "smoke"\nexperiment = "x"\n'
        'looks = [2, 3]\n[set]\nphases = "explore"\n'
    )
    spec = load_spec(grid)
    before = {c.safety: (c.runs, c.steps_per_run) for c in grid_cost(spec, calibration_steps=5)}
    paper = PAPER_TABLE1["hopper"]
    assert before == {
        False: (2, round(3 * paper["SAC"][1])),
        True: (2, round(3 * paper["SAC+Ours"][1])),
    }  # the first look's seeds 0 and 1
    run = tmp_path / "results" / "x" / "hopper" / "sac" / "seed-0"
    assert safex("train", "--task", "hopper", "--profile", "smoke", "--set", "phases=explore",
                 "--out", run).code == 0  # fmt: skip
    log = pd.read_csv(run / "episodes.csv")
    measured = log[log.phase == "explore"].length.mean()
    after = {c.safety: (c.runs, c.steps_per_run) for c in grid_cost(spec, calibration_steps=5)}
    assert after == {False: (1, round(3 * measured)), True: (2, round(3 * measured))}


def test_an_algorithm_over_its_tasks_takes_the_mean_of_its_cells_intervals():
    """Where every cell's interval covers its change, their mean covers the mean change; the
    decision is the rule's, from that interval, and only once every cell has a look."""
    from safex_cli.report.sequential import Look, over_tasks

    rule = StoppingRule((3, 5), ("sac/hopper", "sac/humanoid", "l2e/hopper"))
    looks = {
        "sac/hopper": Look("sac/hopper", 5, "paired", 0.05, -0.02, 0.12, UNDECIDED, "", 60.0),
        "sac/humanoid": Look("sac/humanoid", 3, "paired", 0.01, -0.04, 0.06, EQUIVALENT, "", 104.0),
        "l2e/hopper": None,
    }
    out = over_tasks(rule, looks)
    assert list(out) == ["sac/all"]  # L2E's one cell has no look yet
    mean = out["sac/all"]
    assert (mean.estimate, mean.low, mean.high) == pytest.approx((0.03, -0.03, 0.09))
    assert mean.decision == EQUIVALENT and mean.n == 3  # inside +-10%
    assert mean.paper_pct == pytest.approx(82.0)  # the mean of the cells' paper changes
    alone = StoppingRule((3, 5), ("sac/hopper", "l2e/hopper"))  # one cell each: no mean row
    assert over_tasks(alone, {**looks, "l2e/hopper": looks["sac/hopper"]}) == {}


def test_compare_decides_each_arm_by_the_rule_with_the_arms_as_its_family(safex, tmp_path):
    """`safex compare --looks`: each arm's row is the rule's look at the arm against the
    baseline (the family: the arms), from committed runs; a bad look list is refused."""
    from safex_cli.report.metrics import find_runs, per_run_table
    from safex_cli.report.sequential import StoppingRule, look_at
    from safex_cli.report.stats import paper_change

    root = Path(__file__).parents[1] / "docs" / "results" / "ablations"
    base = root / "reference" / "runs" / "hopper" / "sac"
    arms = {n: root / n / "runs" / "hopper" / "sac+safety" for n in ("reference", "frozen")}
    done = safex("compare", base, *[f"{n}={p}" for n, p in arms.items()], "--out", "c",
                 "--looks", "3,5", "--margin", "5", "--no-figures")  # fmt: skip
    assert done.code == 0, done.err
    text = (tmp_path / "c" / "comparison.md").read_text()
    rule = StoppingRule((3, 5), tuple(arms), 5.0, 0.95)

    def lengths(folder: Path) -> dict[int, float]:
        table = per_run_table(find_runs(folder)[0])
        return dict(zip(table.seed, table.exp_length, strict=True))

    paper = paper_change("sac", "hopper")
    for name, folder in arms.items():
        look = look_at(rule, name, lengths(base), lengths(folder), paper_pct=paper)
        est, low, high = look.change_pct
        assert f"| {name} | 5 | {look.said} | {est:+.1f}% [{low:+.1f}%, {high:+.1f}%]" in text
    assert "holds the paper's" not in text  # +-5% is below the paper's +60.2%
    one_sentence_error(safex("compare", base, arms["frozen"], "--looks", "3,x"), "--looks")
    # a margin at or above the paper's change: said in one sentence, and no bare "equivalent"
    wide = safex("compare", base, f"frozen={arms['frozen']}", "--out", "w", "--looks", "3,5",
                 "--margin", "70", "--no-figures")  # fmt: skip
    assert wide.code == 0, wide.err
    text = (tmp_path / "w" / "comparison.md").read_text()
    assert "The margin +-70% holds the paper's +60.2% on hopper" in " ".join(wide.out.split())
    assert "| frozen | 5 | equivalent within +-70%, which holds the paper's +60.2%: it does not " \
        "exclude the paper's change |" in text, text


def test_a_sitting_starts_only_its_named_cells_on_the_committed_models(tmp_path, monkeypatch):
    """paper-explore's sitting.py: of a round's runs, only the named cells' are planned, their
    +safety runs on data/models/<task>/safety.pt (no recording); the rule is the grid's own; a
    cell not of the grid, or a missing model, is refused in one sentence."""
    import importlib.util

    import safex_cli.grid as grid

    path = Path(__file__).parents[1] / "docs" / "results" / "paper-explore" / "sitting.py"
    loader = importlib.util.spec_from_file_location("sitting", path)
    sitting = importlib.util.module_from_spec(loader)
    loader.loader.exec_module(sitting)
    monkeypatch.chdir(tmp_path)
    for name in ("round_seeds", "prepare_tasks"):  # restored after the test
        monkeypatch.setattr(grid, name, getattr(grid, name))
    (tmp_path / "grid.toml").write_text(
        'cells = ["sac/idp", "l2e/hopper"]\nprofile = "smoke"\nexperiment = "s"\nlooks = [2, 3]\n'
    )
    spec = grid.load_spec(tmp_path / "grid.toml")
    with pytest.raises(SafexError, match="sac/walker2d: not a cell of this grid"):
        sitting.restrict(spec, ["sac/walker2d"])
    sitting.restrict(spec, ["l2e/hopper"])
    seeds, lines = grid.round_seeds(spec)
    assert seeds == {("idp", "sac"): [], ("hopper", "l2e"): [0, 1]}
    assert "this sitting starts l2e/hopper only; sac/idp wait" in lines
    with pytest.raises(SafexError, match=r"data/models/hopper/safety\.pt is missing"):
        grid.prepare_tasks(spec)
    model = tmp_path / "data" / "models" / "hopper" / "safety.pt"
    model.parent.mkdir(parents=True)
    model.touch()  # planning reads no model: only its path goes into the +safety runs' jobs
    jobs = grid.plan(spec, grid.prepare_tasks(spec), seeds)
    assert [(j["algo"], j["task"], j["seed"], j["safety"]) for j in jobs] == [
        ("l2e", "hopper", s, v) for s in (0, 1) for v in (False, True)
    ]
    assert {j["safety_model"] for j in jobs} == {None, "data/models/hopper/safety.pt"}
    assert spec.rule.cells == ("sac/idp", "l2e/hopper")  # the family is the declared one


def test_only_starts_the_named_cells_runs_on_the_models_of_models_dir(safex, hopper_demos):
    """`grid --only sac/hopper --models-dir DIR`: of a round's runs only the named cell's start,
    its +safety runs on DIR/hopper/safety.pt, nothing recorded or pretrained; the other cell's
    runs wait and the family stays the declared one. A cell not of the grid, `only` in a grid
    file, or a model that is missing or for another task is refused in one sentence, no run
    folder written."""
    from safex_cli.demonstrators import record_demos
    from safex_cli.report.metrics import find_runs
    from safex_cli.report.sequential import read_rule

    Path("grid.toml").write_text(
        'cells = ["sac/idp", "sac/hopper"]\nprofile = "smoke"\nexperiment = "o"\nlooks = [2, 3]\n'
    )
    grid = ["grid", "--config", "grid.toml", "--workers", "1"]
    one_sentence_error(safex(*grid, "--only", "sac/walker2d"), "--only", "sac/walker2d")
    one_sentence_error(safex(*grid, "--only", "hopper"), "--only", "sac/idp, sac/hopper")
    Path("only.toml").write_text(Path("grid.toml").read_text() + 'only = ["sac/hopper"]\n')
    one_sentence_error(safex("grid", "--config", "only.toml"), "only.toml", "unknown keys: only")
    models = ["--models-dir", "models"]
    args = ["--epochs", "5", "--val-every", "5", "--val-episodes", "2"]
    one_sentence_error(
        safex(*grid, "--only", "sac/Hopper-v5", *models), "models/idp/safety.pt does not exist"
    )  # every task's model, checked first
    assert safex("pretrain", hopper_demos, *args, "--out", "models/hopper/safety.pt").code == 0
    Path("models/idp").mkdir()
    Path("models/idp/safety.pt").write_bytes(Path("models/hopper/safety.pt").read_bytes())
    one_sentence_error(safex(*grid, "--only", "sac/hopper", *models),
                       "models/idp/safety.pt is a safety model for Hopper-v5")  # fmt: skip
    assert not Path("results").exists()  # refused before anything is said or written
    idp = record_demos("idp", episodes=6, seed=3, out=Path("idp.h5"), progress=False)
    Path("models/idp/safety.pt").unlink()
    assert safex("pretrain", idp, *args, "--out", "models/idp/safety.pt").code == 0

    dry = safex(*grid, "--only", "sac/hopper", *models, "--dry-run")
    assert dry.code == 0, dry.err
    assert "this call starts sac/hopper only; sac/idp wait" in " ".join(dry.out.split())
    assert "4 runs" in dry.out and "| idp" not in dry.out.replace("│", "|")
    done = safex(*grid, "--only", "sac/hopper", *models)
    assert done.code == 0, done.err
    assert "this call starts sac/hopper only; sac/idp wait" in " ".join(done.err.split())
    runs, _ = find_runs(Path("results/o"))
    assert sorted((r.task, r.safety, r.seed) for r in runs) == [
        ("hopper", v, s) for v in (False, True) for s in (0, 1)
    ]
    for seed in (0, 1):
        cfg = json.loads(Path(f"results/o/hopper/sac+safety/seed-{seed}/config.json").read_text())
        assert cfg["safety_model"] == "models/hopper/safety.pt"
    assert not Path("data").exists()  # nothing recorded, nothing pretrained
    assert read_rule(Path("results/o")).cells == ("sac/idp", "sac/hopper")


COST_RULE = StoppingRule((3, 5, 8), ("sac/hopper",), margin_pct=10, metric="acc_reward")


@pytest.mark.parametrize("spread", [0.05, 0.3])
def test_a_rule_on_acc_reward_says_no_cost_wrongly_at_most_its_one_sided_share(spread):
    """paper-task's rule (one cell, looks 3, 5, 8, a -10% margin on Acc Reward), under its own
    stopping: where the true change is the margin's -10%, it claims no cost beyond the margin in
    at most one side of the cell's 5% (2.5%, + 3 Monte Carlo SE); where the truth is no change,
    it claims a cost as rarely. At a spread of 0.05, a true 0 is found no cost beyond the margin
    in nearly every experiment and a true -30% a cost, never no cost."""
    from safex_cli.report.sequential import COST, NO_COST

    rng = np.random.default_rng(13)
    n = 20_000
    z = rng.standard_normal((n, 1, 8))
    at_margin = simulate(COST_RULE, math.log(0.9) + spread * z)
    wrong = (at_margin.decision == DECISIONS.index(NO_COST)).mean()
    assert wrong <= 0.025 + 3 * mc_se(0.025, n), wrong
    none = simulate(COST_RULE, spread * z)
    assert (none.decision == DECISIONS.index(COST)).mean() <= 0.025 + 3 * mc_se(0.025, n)
    if spread == 0.05:
        assert (none.decision == DECISIONS.index(NO_COST)).mean() > 0.95
        costly = simulate(COST_RULE, math.log(0.7) + spread * z)
        assert (costly.decision == DECISIONS.index(COST)).mean() > 0.95
        assert (costly.decision == DECISIONS.index(NO_COST)).sum() == 0
    decided = set(DECISIONS[i] for i in np.unique(none.decision))  # only the cost question's
    assert decided <= set(COST_RULE.decisions) == {NO_COST, COST, UNDECIDED}, decided
    assert UNDECIDED in RULE.decisions and NO_COST not in RULE.decisions


def test_a_rule_on_acc_reward_decides_in_its_order_and_as_simulate_does():
    from safex_cli.report.sequential import COST, NO_COST, decide_cost

    assert decide_cost(-0.05, 0.3, 10) == NO_COST  # a loss beyond 10% ruled out
    assert decide_cost(0.01, 0.05, 10) == NO_COST  # a gain: no cost, not "a change"
    assert decide_cost(math.log1p(-0.1), 0.3, 10) == UNDECIDED  # the lower end at the margin
    assert decide_cost(-0.5, -0.01, 10) == COST
    assert decide_cost(-0.08, -0.01, 10) == NO_COST  # a small cost inside the margin: first
    rng = np.random.default_rng(17)
    for _ in range(30):
        d = rng.choice([0.0, -0.1, -0.4]) + rng.choice([0.02, 0.1, 0.3]) * rng.standard_normal(8)
        sim = simulate(COST_RULE, d.reshape(1, 1, 8))
        n = int(sim.seeds[0, 0])
        look = look_at(COST_RULE, "sac/hopper", {s: 3000.0 for s in range(n)},
                       {s: 3000.0 * math.exp(d[s]) for s in range(n)}, paper_pct=60.0)  # fmt: skip
        assert look.n == n and look.decision == DECISIONS[sim.decision[0, 0]]
        assert look.low == pytest.approx(sim.low[0, 0])
        assert (next_seeds(COST_RULE, look) is None) == (look.decision != UNDECIDED or n == 8)


def test_a_rule_file_keeps_its_metric_and_an_older_one_decides_on_exploration_length(tmp_path):
    """rule.json round-trips the metric; a file written before rules had one reads as the
    exploration length's rule (the documented default); an unknown metric, or a NaN or
    non-positive value of it (a run with no task phase has no Acc Reward), is refused in one
    sentence naming it."""
    from safex_cli.report.sequential import keep_rule, read_rule

    keep_rule(COST_RULE, tmp_path / "new")
    assert read_rule(tmp_path / "new") == COST_RULE
    assert json.loads((tmp_path / "new" / "rule.json").read_text())["metric"] == "acc_reward"
    (tmp_path / "old").mkdir()
    older = {"looks": [3, 5, 8], "cells": ["sac/hopper"], "margin_pct": 10.0, "level": 0.95}
    (tmp_path / "old" / "rule.json").write_text(json.dumps(older))
    old = read_rule(tmp_path / "old")
    assert old.metric == "exp_length" and not old.asks_cost and COST_RULE.asks_cost
    with pytest.raises(SafexError, match="decides on exp_length or acc_reward, not 'return'"):
        StoppingRule((3, 5), ("sac/hopper",), metric="return")
    plain = {0: 3000.0, 1: 2900.0, 2: 3100.0}
    for bad in (float("nan"), 0.0, -12.0):
        with pytest.raises(SafexError, match=r"sac/hopper's \+safety seed 1 has Acc Reward"):
            look_at(COST_RULE, "sac/hopper", plain, {0: 3000.0, 1: bad, 2: 3000.0})


def test_a_report_under_a_rule_on_acc_reward_decides_on_acc_reward(safex, tmp_path):
    """The medium scale's committed Hopper SAC runs (both phases, 5 seeds an arm), under a rule
    on Acc Reward (looks 3, 5): report.md, results.md and the cell page give the look at 5 on
    Acc Reward (what look_at computes from the runs' Acc Reward), the arms' Acc Reward and Task
    Length, and no exploration-length decision; a grid in rounds on Acc Reward whose runs play
    no task phase is refused in one sentence."""
    import shutil

    from safex_cli.report.metrics import find_runs, per_run_table
    from safex_cli.report.sequential import keep_rule

    source = Path(__file__).parents[1] / "docs" / "results" / "medium" / "runs" / "hopper"
    folder = tmp_path / "results" / "cost"
    shutil.copytree(source, folder / "hopper")
    rule = StoppingRule((3, 5), ("sac/hopper",), 10.0, 0.95, "acc_reward")
    keep_rule(rule, folder)
    done = safex("report", folder, "--out", "rep", "--no-figures")
    assert done.code == 0, done.err
    table = per_run_table(find_runs(folder)[0])
    arms = [{int(r.seed): r.acc_reward for r in table[table.safety == s].itertuples()}
            for s in (False, True)]  # fmt: skip
    look = look_at(rule, "sac/hopper", *arms)
    est, low, high = look.change_pct
    text = (tmp_path / "rep" / "report.md").read_text()
    assert "## Decisions by the stopping rule, on Acc Reward" in text
    assert f"| sac/hopper | 5 | {look.said} | {est:+.1f}% [{low:+.1f}%, {high:+.1f}%] |" in text
    assert "equivalent" not in text.split("## Decisions by the stopping rule")[1]
    results = (tmp_path / "rep" / "results.md").read_text()
    mean = [np.mean(list(a.values())) for a in arms]
    assert f"| SAC on Hopper | 5 | {look.said} | {est:+.1f}% [" in results
    assert f"{mean[0]:.1f} ± " in results and f"{mean[1]:.1f} ± " in results
    assert "| 3659 -> 3539 |" in results  # the paper's Acc Reward beside them
    page = (tmp_path / "rep" / "cells" / "sac-hopper.md").read_text()
    assert f"**{look.said}** at the look of 5 seeds per arm: the change in Acc Reward" in page
    (tmp_path / "grid.toml").write_text(
        'tasks = ["hopper"]\nalgos = ["sac"]\nprofile = "smoke"\nexperiment = "x"\n'
        'looks = [2, 3]\nmetric = "acc_reward"\n[set]\nphases = "explore"\n'
    )
    refused = safex("grid", "--config", "grid.toml", "--dry-run")
    one_sentence_error(refused, "acc_reward decides on the task phase", "phases = explore")
