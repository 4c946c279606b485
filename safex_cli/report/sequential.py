"""Rounds of seeds under a stopping rule declared before the data (docs/statistics.md).

A cell (an algorithm on a task) is looked at after 3, then 5, then 8 seeds per arm, say; at
each look its change in exploration length gets an interval that holds *simultaneously over all
the looks*, so that stopping a cell as soon as its interval decides it claims no more than a
fixed design would. The interval is the paired t interval of the per-seed log ratios on seeds
0..n-1 with a critical value for a common per-look level ``a`` (Pocock's boundary, on the
p-value scale): ``a`` is calibrated so that, for normal per-seed log ratios of any mean and
spread, the chance that *some* look's interval misses the truth is the cell's share of the
error, ``(1 - level) / cells`` (Bonferroni over the declared family). The t statistics of the
looks are pivots, free of the mean and the spread, so ``a`` depends only on the looks and that
share; it is found once on a fixed set of simulated experiments.

The rule decides on one per-run metric, declared with it: the exploration length (the
question of a change) or the task phase's Acc Reward (the question of a cost). Decisions on the
exploration length, in this order, each from the cell's interval at its look: **a change** when
it excludes 0; **equivalent** when it lies inside the declared margin; where the paper's change
is positive, **the paper's change excluded** when its upper end lies below it; otherwise
**undecided**, and the cell gets the next look's seeds (at the last look it stays undecided).
On Acc Reward: **no cost beyond the margin** when the interval's lower end lies above -margin;
otherwise **a cost** when its upper end lies below 0; otherwise **undecided**.
"""

from __future__ import annotations

import functools
import itertools
import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from safex_cli.errors import SafexError
from safex_cli.report.stats import Estimate, one_ratio, paired, unpaired

CALIBRATION_EXPERIMENTS = 400_000  # the simulated experiments the per-look level is fitted on
CALIBRATION_SEED = 20261218

CHANGE, EQUIVALENT, PAPER_EXCLUDED, UNDECIDED, NO_COST, COST = (
    "a change",
    "equivalent",
    "the paper's change excluded",
    "undecided",
    "no cost beyond the margin",
    "a cost",
)
DECISIONS = (CHANGE, EQUIVALENT, PAPER_EXCLUDED, UNDECIDED, NO_COST, COST)
# the per-run metrics a rule may decide on (metrics.per_run_table's columns), as a reader names
# them; exploration length asks whether the enhancement changes it, Acc Reward whether it costs
METRICS = {"exp_length": "Exp. Length", "acc_reward": "Acc Reward"}


@dataclass(frozen=True)
class StoppingRule:
    """Everything the rule needs, fixed before the data: the looks (seeds per arm, increasing),
    the declared family of cells (``algo/task`` names: the plan, not whatever has run), the
    equivalence margin in % (an interval inside [-margin, +margin] is "equivalent") and the
    family-wise confidence level; and the per-run metric it decides on (a key of
    :data:`METRICS`: ``exp_length``, the question of a change, or ``acc_reward``, of a cost)."""

    looks: tuple[int, ...]
    cells: tuple[str, ...]
    margin_pct: float = 10.0
    level: float = 0.95
    metric: str = "exp_length"

    def __post_init__(self) -> None:
        looks = tuple(int(n) for n in self.looks)
        if not looks or looks[0] < 2 or any(b <= a for a, b in itertools.pairwise(looks)):
            raise SafexError(
                f"The looks {list(self.looks)} must be increasing seed counts of at least 2 "
                "(an interval needs a spread)."
            )
        if not self.cells or len(set(self.cells)) != len(self.cells):
            raise SafexError("A stopping rule declares its cells, each once.")
        if not 0 < self.margin_pct < 100:
            raise SafexError(f"The equivalence margin {self.margin_pct}% must lie in (0, 100).")
        if not 0.5 < self.level < 1:
            raise SafexError(f"The confidence level {self.level} must lie in (0.5, 1).")
        if self.metric not in METRICS:
            raise SafexError(
                f"A stopping rule decides on {' or '.join(METRICS)}, not {self.metric!r}."
            )
        object.__setattr__(self, "looks", looks)
        object.__setattr__(self, "cells", tuple(self.cells))

    @property
    def cell_alpha(self) -> float:
        """Each cell's share of the family-wise error (Bonferroni)."""
        return (1 - self.level) / len(self.cells)

    @property
    def look_alpha(self) -> float:
        """The two-sided level every look's interval is taken at (Pocock, p-value scale)."""
        return look_alpha(self.looks, self.cell_alpha)

    @property
    def asks_cost(self) -> bool:
        """Whether the rule asks the question of a cost (Acc Reward) rather than of a change."""
        return self.metric == "acc_reward"

    @property
    def decisions(self) -> tuple[str, ...]:
        """The decisions this rule's question can end in (a subset of :data:`DECISIONS`)."""
        if self.asks_cost:
            return (NO_COST, COST, UNDECIDED)
        return (CHANGE, EQUIVALENT, PAPER_EXCLUDED, UNDECIDED)

    def decide(self, low: float, high: float, paper_pct: float | None) -> str:
        """The rule's decision from an interval of the log ratio of its metric."""
        if self.asks_cost:
            return decide_cost(low, high, self.margin_pct)
        return decide(low, high, self.margin_pct, paper_pct)

    def critical(self, n: int, df: float | None = None) -> float:
        """The t critical value of the look at ``n`` seeds (``df``: its degrees of freedom,
        ``n - 1`` paired)."""
        return float(stats.t.ppf(1 - self.look_alpha / 2, n - 1 if df is None else df))


@functools.lru_cache(maxsize=64)
def look_alpha(looks: tuple[int, ...], alpha: float) -> float:
    """The common per-look two-sided level ``a`` at which some look of ``looks`` misses, for
    normal per-seed log ratios, with probability ``alpha``: the root of the exceedance on a fixed
    set of simulated experiments (seeded, so the rule is the same on every machine)."""
    rng = np.random.default_rng(CALIBRATION_SEED)
    z = rng.standard_normal((CALIBRATION_EXPERIMENTS, looks[-1]))
    cums, cumsq = np.cumsum(z, axis=1), np.cumsum(z * z, axis=1)
    t = []
    for n in looks:  # |t| of the first n seeds' mean
        mean = cums[:, n - 1] / n
        var = (cumsq[:, n - 1] - n * mean**2) / (n - 1)
        t.append(np.abs(mean) / np.sqrt(var / n))
    stat = np.stack(t, axis=1)
    dfs = np.array([n - 1 for n in looks], dtype=float)
    # the smallest p-value over the looks: some look rejects at a when it is below a
    p_min = (2 * stats.t.sf(stat, dfs)).min(axis=1)
    return float(np.quantile(p_min, alpha, method="inverted_cdf"))


def naive_alpha(rule: StoppingRule) -> float:
    """The level of the rule that pays nothing: a fixed-sample 95% interval at every look."""
    return 1 - rule.level


@dataclass
class Look:
    """One cell at one look: its interval (log scale and %), its design and its decision."""

    cell: str
    n: int  # seeds per arm used (the look's)
    design: str  # "paired" or "welch" (every pair in one ratio)
    estimate: float  # log ratio
    low: float
    high: float
    decision: str
    note: str = ""  # what was ignored or is awaited
    paper_pct: float | None = None  # the paper's change for the cell, which the decision used
    margin_pct: float | None = None  # the rule's equivalence margin

    @property
    def said(self) -> str:
        """The decision in words a reader cannot take for a verdict on the paper: an
        equivalence whose margin holds the paper's change does not exclude that change."""
        if self.decision == EQUIVALENT and margin_holds_paper(self.margin_pct, self.paper_pct):
            return (
                f"equivalent within +-{self.margin_pct:g}%, which holds the paper's "
                f"{self.paper_pct:+.1f}%: it does not exclude the paper's change"
            )
        return self.decision

    @property
    def change_pct(self) -> tuple[float, float, float]:
        return tuple(100 * math.expm1(v) for v in (self.estimate, self.low, self.high))

    @property
    def smallest_margin_pct(self) -> float:
        """The smallest symmetric margin the interval lies inside, in %: max(|low|, |high|)."""
        low, high = 100 * math.expm1(self.low), 100 * math.expm1(self.high)
        return max(abs(low), abs(high))


def margin_holds_paper(margin_pct: float | None, paper_pct: float | None) -> bool:
    """Whether an equivalence margin holds the paper's change (|change| <= margin): there
    "equivalent" includes the very claim it would test (docs/statistics.md)."""
    return margin_pct is not None and paper_pct is not None and abs(paper_pct) <= margin_pct


def decide(low: float, high: float, margin_pct: float, paper_pct: float | None) -> str:
    """The rule's decision from an interval of the log ratio."""
    if low > 0 or high < 0:
        return CHANGE
    if math.log1p(-margin_pct / 100) <= low and high <= math.log1p(margin_pct / 100):
        return EQUIVALENT
    if paper_pct is not None and paper_pct > 0 and high < math.log1p(paper_pct / 100):
        return PAPER_EXCLUDED
    return UNDECIDED


def decide_cost(low: float, high: float, margin_pct: float) -> str:
    """The rule's decision on Acc Reward from an interval of its log ratio: no cost beyond the
    margin when the lower end lies above -margin, else a cost when the upper end lies below 0."""
    if low > math.log1p(-margin_pct / 100):
        return NO_COST
    if high < 0:
        return COST
    return UNDECIDED


def interval(
    rule: StoppingRule, plain: np.ndarray, safe: np.ndarray
) -> tuple[str, Estimate, float]:
    """The design, the estimate and the critical value of a look over paired seeds."""
    n = len(plain)
    if one_ratio(plain, safe):  # no spread to pair on: Welch's, valid, conservative
        est = unpaired(plain, safe)
        return "welch", est, rule.critical(n, est.df)
    est = paired(plain, safe)
    return "paired", est, rule.critical(n)


def look_at(
    rule: StoppingRule,
    cell: str,
    plain: dict[int, float],
    safe: dict[int, float],
    paper_pct: float | None = None,
) -> Look | None:
    """The cell at its latest complete look: seeds 0..n-1 of both arms for the largest look n
    they cover (``plain`` and ``safe``: the rule's metric by seed). Seeds beyond that look are
    ignored and said so; a missing seed below the next look is awaited and said so. None before
    the first look is complete. A value that has no logarithm (not positive, or NaN: a run that
    played no task phase has no Acc Reward) is refused in one sentence, never left out."""
    if cell not in rule.cells:
        raise SafexError(
            f"{cell} is not one of the rule's declared cells ({', '.join(rule.cells)})."
        )
    whole = 0  # seeds 0..whole-1 present in both arms
    while whole in plain and whole in safe:
        whole += 1
    done = [n for n in rule.looks if n <= whole]
    if not done:
        return None
    n, notes = done[-1], []
    extra = sorted(s for s in set(plain) | set(safe) if s >= n)
    if extra:
        seeds = f"seed{'s' if len(extra) > 1 else ''} {', '.join(map(str, extra))}"
        notes.append(f"{seeds} ignored: beyond the look at {n}")
    if any(s > whole for s in extra):  # seeds past a hole: the hole is a failed or missing run
        notes.append(f"seed {whole} missing in an arm: the next look waits for it")
    xs = np.array([plain[s] for s in range(n)], dtype=float)
    ys = np.array([safe[s] for s in range(n)], dtype=float)
    for arm, values in (("plain", xs), ("+safety", ys)):
        bad = [s for s in range(n) if not (np.isfinite(values[s]) and values[s] > 0)]
        if bad:
            raise SafexError(
                f"{cell}'s {arm} seed {bad[0]} has {METRICS[rule.metric]} {values[bad[0]]:g}: the "
                "rule decides on its logarithm, which needs a positive value"
                + (" (a run without a task phase has no Acc Reward)." if rule.asks_cost else ".")
            )
    design, est, crit = interval(rule, xs, ys)
    low, high = est.value - crit * est.se, est.value + crit * est.se
    decision = rule.decide(low, high, paper_pct)
    return Look(
        cell, n, design, est.value, low, high, decision, "; ".join(notes), paper_pct,
        rule.margin_pct,
    )  # fmt: skip


def next_seeds(rule: StoppingRule, look: Look | None) -> int | None:
    """Seeds per arm the cell needs next: the first look while it has none, the next look while
    it is undecided, None once decided or at its last look."""
    if look is None:
        return rule.looks[0]
    if look.decision != UNDECIDED:
        return None
    later = [n for n in rule.looks if n > look.n]
    return later[0] if later else None


@dataclass
class Simulated:
    """The rule run on simulated experiments: per experiment and cell, the decision's index in
    :data:`DECISIONS`, the seeds per arm it used, and its last interval (log scale)."""

    decision: np.ndarray  # (experiments, cells) int
    seeds: np.ndarray  # (experiments, cells) int
    low: np.ndarray
    high: np.ndarray


def simulate(
    rule: StoppingRule, d: np.ndarray, paper_pct: list[float | None] | None = None
) -> Simulated:
    """Run the rule, paired, on per-seed log ratios ``d`` (experiments, cells, at least the last
    look's seeds), each cell stopping at its first decided look: what :func:`look_at` decides,
    vectorised (tests/test_sequential.py checks the two agree)."""
    e, m, _ = d.shape
    paper = paper_pct if paper_pct is not None else [None] * m
    decision = np.full((e, m), DECISIONS.index(UNDECIDED))
    seeds = np.zeros((e, m), dtype=int)
    low, high = np.full((e, m), np.nan), np.full((e, m), np.nan)
    open_ = np.ones((e, m), dtype=bool)
    lo_m, hi_m = math.log1p(-rule.margin_pct / 100), math.log1p(rule.margin_pct / 100)
    for n in rule.looks:
        x = d[:, :, :n]
        mean, se = x.mean(-1), x.std(-1, ddof=1) / math.sqrt(n)
        crit = rule.critical(n)
        a, b = mean - crit * se, mean + crit * se
        now = np.full((e, m), DECISIONS.index(UNDECIDED))
        if rule.asks_cost:  # the later np.where wins: the declared order, reversed
            now = np.where(b < 0, DECISIONS.index(COST), now)
            now = np.where(a > lo_m, DECISIONS.index(NO_COST), now)
        else:
            excluded = np.array([math.log1p(p / 100) if p and p > 0 else -np.inf for p in paper])
            now = np.where(b < excluded, DECISIONS.index(PAPER_EXCLUDED), now)
            now = np.where((lo_m <= a) & (b <= hi_m), DECISIONS.index(EQUIVALENT), now)
            now = np.where((a > 0) | (b < 0), DECISIONS.index(CHANGE), now)
        for target, value in ((decision, now), (low, a), (high, b)):
            target[open_] = value[open_]
        seeds[open_] = n
        open_ &= now == DECISIONS.index(UNDECIDED)
    return Simulated(decision, seeds, low, high)


RULE_FILE = "rule.json"  # in the experiment's results folder: the rule its rounds run by


def rule_dict(rule: StoppingRule) -> dict:
    return {
        "looks": list(rule.looks),
        "cells": list(rule.cells),
        "margin_pct": rule.margin_pct,
        "level": rule.level,
        "metric": rule.metric,
    }


def read_rule(folder: Path) -> StoppingRule | None:
    """The rule an experiment's rounds run by, kept in its folder; None for an experiment not
    run in rounds. A rule file without a metric (written before rules had one) decides on the
    exploration length, as every rule did then."""
    path = Path(folder) / RULE_FILE
    if not path.is_file():
        return None
    try:
        saved = json.loads(path.read_text())
        return StoppingRule(
            tuple(saved["looks"]),
            tuple(saved["cells"]),
            saved["margin_pct"],
            saved["level"],
            saved.get("metric", "exp_length"),
        )
    except (ValueError, KeyError, TypeError) as e:
        raise SafexError(f"{path} is not a stopping rule, or it is damaged.") from e
    except SafexError as e:  # well formed, but a rule that cannot work (an unknown metric...)
        said = str(e)
        raise SafexError(
            f"{path} holds a rule that cannot work: {said[0].lower()}{said[1:]}"
        ) from e


def keep_rule(rule: StoppingRule, folder: Path) -> None:
    """Write the rule into the experiment's folder at its first round; refuse, in one sentence,
    a later round under another rule (the rule is declared before the data, not after)."""
    from safex_cli.files import atomic_write

    if not check_rule(rule, folder):
        Path(folder).mkdir(parents=True, exist_ok=True)
        atomic_write(Path(folder) / RULE_FILE, json.dumps(rule_dict(rule), indent=2) + "\n")


def check_rule(rule: StoppingRule, folder: Path) -> bool:
    """Whether the experiment's folder holds its rule already (a damaged one, or another rule
    than ``rule``, is refused in one sentence); a plan or a price reads it so, writing nothing."""
    saved = read_rule(folder)
    if saved is None:
        return False
    if saved != rule:
        raise SafexError(
            f"{Path(folder) / RULE_FILE} holds the rule this experiment's rounds began under "
            f"(looks {list(saved.looks)}, {len(saved.cells)} cells, margin {saved.margin_pct}%, "
            f"level {saved.level}, on {saved.metric}); this grid declares another: a rule is not "
            "changed once its rounds have begun (give the grid another experiment)."
        )
    return True


def cell_name(algo: str, task: str) -> str:
    return f"{algo}/{task}"


def cell_looks(
    rule: StoppingRule, per_run: pd.DataFrame, paper: Callable[[str, str], float | None]
) -> dict[str, Look | None]:
    """Every declared cell at its latest complete look, from a per-run table of finished runs
    (``metrics.per_run_table``: task, algo, safety, seed and the rule's metric);
    ``paper(algo, task)``: the paper's change in exploration length in %, or None (a rule on
    Acc Reward reads none)."""
    out: dict[str, Look | None] = {}
    if per_run.empty:  # no finished run yet: every cell before its first look
        return dict.fromkeys(rule.cells)
    for cell in rule.cells:
        algo, task = cell.split("/", 1)
        rows = per_run[(per_run.algo == algo) & (per_run.task == task)]
        arms = [
            {
                int(r.seed): float(getattr(r, rule.metric))
                for r in rows[rows.safety == safety].itertuples()
            }
            for safety in (False, True)
        ]
        paper_pct = None if rule.asks_cost else paper(algo, task)
        out[cell] = look_at(rule, cell, *arms, paper_pct=paper_pct)
    return out


def over_tasks(rule: StoppingRule, looks: dict[str, Look | None]) -> dict[str, Look]:
    """Per algorithm whose every declared cell has a look: the mean of its cells' log ratios,
    with the mean of their sequential intervals as its interval, and the rule's decision from
    it. Where every cell's interval covers its own change (the family's 95%, simultaneously),
    their mean covers the mean change: valid at the family's level, conservative. An algorithm
    of one declared cell has no such row: its mean is that cell."""
    out = {}
    for algo in dict.fromkeys(cell.split("/", 1)[0] for cell in rule.cells):
        cells = [c for c in rule.cells if c.split("/", 1)[0] == algo]
        got = [looks.get(c) for c in cells]
        if len(got) < 2 or any(g is None for g in got):
            continue
        papers = [g.paper_pct for g in got]
        mean_paper = None if None in papers else float(np.mean(papers))
        low = float(np.mean([g.low for g in got]))
        high = float(np.mean([g.high for g in got]))
        out[f"{algo}/all"] = Look(
            f"{algo}/all", min(g.n for g in got), "mean of the cells' intervals",
            float(np.mean([g.estimate for g in got])), low, high,
            rule.decide(low, high, mean_paper),
            f"{len(cells)} task{'s' if len(cells) > 1 else ''}", mean_paper, rule.margin_pct,
        )  # fmt: skip
    return out


def decision_row(name: str, seeds: str, look: Look, cost: bool = False) -> str:
    """One row of the report's decisions table (``cost``: of a rule on Acc Reward)."""
    est, low, high = look.change_pct
    note = f" ({look.note})" if look.note and not name.endswith(look.note) else ""
    head = f"| {name} | {seeds} | {look.said}{note} | {est:+.1f}% [{low:+.1f}%, {high:+.1f}%] |"
    if cost:  # the loss the interval rules out: all of it beyond its lower end
        ruled_out = "any loss" if low >= 0 else f"a loss beyond {-low:.1f}%"
        return f"{head} {ruled_out} | {look.design} |"
    paper = look.paper_pct
    shown = "" if paper is None else f"{paper:+.1f}%"
    excluded = "" if paper is None else ("yes" if high < paper else "no")
    return f"{head} {look.smallest_margin_pct:.1f}% | {shown} | {excluded} | {look.design} |"


def _rule_line(rule: StoppingRule) -> str:
    return (
        f"Looks {', '.join(map(str, rule.looks))} seeds per arm; {len(rule.cells)} declared "
        f"cell{'s' if len(rule.cells) > 1 else ''}, each at {100 * rule.cell_alpha:.3g}% of the "
        f"family's {100 * (1 - rule.level):.3g}% (Bonferroni); every look's interval at the level "
        f"{rule.look_alpha:.4g}, simultaneous over the looks (docs/statistics.md)"
    )


def _decision_rows(
    rule: StoppingRule, looks: dict[str, Look | None], no_look: Callable[[str], str]
) -> list[str]:
    """The decisions table's rows: each declared cell (``no_look(cell)`` before its first look),
    then each algorithm over its tasks."""
    rows = [
        no_look(cell)
        if (look := looks.get(cell)) is None
        else decision_row(cell, str(look.n), look, rule.asks_cost)
        for cell in rule.cells
    ]
    for cell, look in over_tasks(rule, looks).items():
        name = f"{cell.split('/', 1)[0]} over {look.note}"
        rows.append(decision_row(name, f"{look.n}+", look, rule.asks_cost))
    return rows


def cost_decision_lines(rule: StoppingRule, looks: dict[str, Look | None]) -> list[str]:
    """decision_lines for a rule on Acc Reward: the question of a cost, +safety against plain."""
    lines = [
        "## Decisions by the stopping rule, on Acc Reward",
        "",
        f"{_rule_line(rule)}; on the per-seed log ratio of Acc Reward (the highest task-phase "
        f"return), +safety over plain: *no cost beyond the margin* when the interval's lower end "
        f"lies above -{rule.margin_pct:g}%, else *a cost* when its upper end lies below 0, else "
        "*undecided*.",
        "",
        "| cell | seeds | decision | change in Acc Reward [sequential interval] | ruled out "
        "| design |",
        "|---|---|---|---|---|---|",
    ]
    lines += _decision_rows(rule, looks, lambda c: f"| {c} | - | no complete look yet | | | |")
    lines += [
        "",
        "'ruled out' is the loss of Acc Reward the interval excludes at the declared level: "
        "every loss beyond its lower end. The inference holds for the one demonstrator and the "
        "one pretrained safety model each task's cell uses.",
        "",
    ]
    return lines


# Said above the fixed-sample statistics of an experiment run in rounds: read at the seed counts
# the rule's looks reached, a fixed-sample 95% interval does not keep its 95%.
FIXED_SAMPLE_HEADING = "## The fixed-sample analysis (secondary)"
FIXED_SAMPLE_NOTE = (
    "This experiment runs in rounds under a stopping rule, so this section is a secondary, "
    "fixed-sample analysis at the seed counts the rule's looks reached: its 95% does not hold "
    "under those looks (read at every look, a fixed-sample interval claims a change where there "
    "is none more often than 5%: docs/statistics.md). The decisions are the rule's, in the next "
    "section."
)


def decision_lines(
    rule: StoppingRule, looks: dict[str, Look | None], paper: Callable[[str, str], float | None]
) -> list[str]:
    """The report's section on the rule: each declared cell's decision, seeds, sequential
    interval, the smallest symmetric margin the interval lies inside and whether it excludes the
    paper's change (for a rule on Acc Reward: the loss it rules out); the rule itself; and the
    scope of the inference."""
    if rule.asks_cost:
        return cost_decision_lines(rule, looks)
    lines = [
        "## Decisions by the stopping rule",
        "",
        f"{_rule_line(rule)}; equivalence margin +-{rule.margin_pct:g}%.",
        "",
        "| cell | seeds | decision | change [sequential interval] | inside +- | paper | paper's"
        " change excluded | design |",
        "|---|---|---|---|---|---|---|---|",
    ]

    def no_look(cell: str) -> str:
        change = paper(*cell.split("/", 1))
        shown = "" if change is None else f"{change:+.1f}%"
        return f"| {cell} | - | no complete look yet | | | {shown} | | |"

    lines += _decision_rows(rule, looks, no_look)
    lines += [
        "",
        "An algorithm over its tasks: the mean of its cells' log ratios, its interval the mean of "
        "their sequential intervals (where each covers its cell's change, as all do together at "
        "the family's level, the mean covers the mean change: valid, conservative).",
        "'inside +-' is the smallest symmetric margin the interval lies inside: the change the "
        "data rule out at the declared level. The inference holds for the one demonstrator and "
        "the one pretrained safety model each task's cell uses; another demonstration set is "
        "another experiment.",
        "",
    ]
    return lines
