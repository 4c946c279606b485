"""Does the safety model lengthen exploration? Intervals that cover what they claim.

``docs/statistics.md`` says which analysis is primary and why; in short, for each algorithm,
per task and over all tasks, on the log scale (a change in % is ``100 * (exp(d) - 1)``):

- **unpaired** (always): the log of the ratio of mean Exp. Lengths, its delta-method standard
  error ``sqrt(s_a^2 / (n_a m_a^2) + s_b^2 / (n_b m_b^2))`` and a Welch t interval with
  Satterthwaite's degrees of freedom; over tasks the mean of the per-task log ratios, its
  combined standard error and degrees of freedom. Beside it an exact (or seeded Monte-Carlo)
  permutation p-value, stratified by task;
- **paired** (where both arms of every seed share their random numbers, ``config.json``'s
  ``rng``, and the seeds' ratios are not all one): the mean over seeds of the per-seed log ratio
  with a t interval over seeds, and the correlation between the arms' log lengths. It is then
  the primary analysis;
- **seeds needed**: the seeds per arm that would detect the paper's change at the variance seen
  here with 80% power in a two-sided 5% t test of the design used (paired or not), from the
  noncentral t distribution;
- the percentile bootstrap of the ratio (secondary: it covers less than 95% at 5 seeds), the
  probability of improvement and the IQM, as Agarwal et al. (2021) report them.

``compare_arms`` sets several arms against one baseline (ablations): Dunnett's many-to-one
test on log lengths for unpaired arms, paired t tests with Holm's adjustment for paired ones.
"""

from __future__ import annotations

import itertools
import math
import zlib
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import optimize, stats

from safex_cli.algorithms import label
from safex_cli.report.paper import PAPER_ROWS, PAPER_TABLE1, exp_length_gains
from safex_cli.tasks import EPISODE_CAP

LEVEL = 0.95
POWER = 0.8
EXACT_LIMIT = 1_000_000  # permutations enumerated whole up to this many, else sampled
SPREAD_SEEDS = 2  # the fewest seeds per arm with a spread: one seed has no variance


def pct(log_ratio: float) -> float:
    """A log ratio as a % change."""
    return 100.0 * math.expm1(log_ratio)


@dataclass(frozen=True)
class Estimate:
    """A log ratio, the variance components of its standard error and their degrees of freedom
    (for Satterthwaite's approximation)."""

    value: float
    parts: tuple[tuple[float, float], ...]  # (variance component, its degrees of freedom)

    @property
    def se(self) -> float:
        return math.sqrt(sum(v for v, _ in self.parts))

    @property
    def df(self) -> float:
        """Satterthwaite: (sum v)^2 / sum(v^2 / nu); infinite for a zero variance."""
        total = sum(v for v, _ in self.parts)
        denom = sum(v * v / nu for v, nu in self.parts)
        return total * total / denom if denom > 0 else math.inf

    def interval(self, level: float = LEVEL) -> tuple[float, float]:
        """The t interval, in % change."""
        if not all(math.isfinite(v) for v, _ in self.parts):
            return math.nan, math.nan
        half = 0.0 if self.se == 0 else stats.t.ppf(0.5 + level / 2, self.df) * self.se
        return pct(self.value - half), pct(self.value + half)

    def p_value(self) -> float:
        """Two-sided p of the t test of no change."""
        if self.se == 0 or not math.isfinite(self.se):
            return math.nan
        return float(2 * stats.t.sf(abs(self.value) / self.se, self.df))


def _var_of_log_mean(x: np.ndarray) -> tuple[float, float]:
    """(variance of log(mean x) by the delta method, its degrees of freedom)."""
    n = len(x)
    if n < SPREAD_SEEDS:
        return math.nan, math.nan
    return float(x.var(ddof=1) / (n * x.mean() ** 2)), float(n - 1)


def unpaired(plain: np.ndarray, safe: np.ndarray) -> Estimate:
    """log(mean safe / mean plain), delta-method SE, Welch-Satterthwaite df."""
    value = math.log(safe.mean() / plain.mean())
    return Estimate(value, (_var_of_log_mean(safe), _var_of_log_mean(plain)))


def paired(plain: np.ndarray, safe: np.ndarray) -> Estimate:
    """The mean over seeds of log(safe / plain), the arms aligned by seed; SE over seeds."""
    d = np.log(safe) - np.log(plain)
    n = len(d)
    var = float(d.var(ddof=1) / n) if n > 1 else math.nan
    return Estimate(float(d.mean()), ((var, float(n - 1)),))


def one_ratio(plain: np.ndarray, safe: np.ndarray) -> bool:
    """Are the arms of every seed in one ratio (identical lengths, say)? The paired interval
    would then be a point and its p undefined, a certainty a few seeds cannot give; Welch's
    stays valid (conservative under shared random numbers) and its estimate is then the same."""
    return bool(np.ptp(np.log(safe) - np.log(plain)) == 0)


def combine(estimates: list[Estimate]) -> Estimate:
    """The mean of per-task estimates, each task one stratum (independent)."""
    k = len(estimates)
    parts = tuple((v / k**2, nu) for e in estimates for v, nu in e.parts)
    return Estimate(float(np.mean([e.value for e in estimates])), parts)


def permutation_p(
    cells: list[tuple[np.ndarray, np.ndarray]], draws: int = 20_000, exact_limit: int = EXACT_LIMIT
) -> float:
    """Two-sided p of the mean per-task log ratio of means, the arm labels permuted within each
    task: exact when there are at most ``exact_limit`` relabellings, else ``draws`` seeded
    random ones (counting the observed one)."""
    per_task = []
    for plain, safe in cells:
        pooled = np.concatenate([plain, safe])
        n, k = len(pooled), len(safe)
        per_task.append((pooled, k, math.comb(n, k)))
    observed = float(np.mean([math.log(s.mean() / p.mean()) for p, s in cells]))
    tol = 1e-12 * max(1.0, abs(observed))
    if math.prod(c for _, _, c in per_task) <= exact_limit:
        total = np.zeros(1)
        for pooled, k, _ in per_task:
            values = np.array([_log_ratio(pooled, idx) for idx in
                               itertools.combinations(range(len(pooled)), k)])  # fmt: skip
            total = (total[:, None] + values[None, :]).ravel()
        stat = total / len(cells)
        return float(np.mean(np.abs(stat) >= abs(observed) - tol))
    rng = np.random.default_rng(0)
    stat = np.zeros(draws)
    for pooled, k, _ in per_task:
        perm = rng.permuted(np.tile(pooled, (draws, 1)), axis=1)
        stat += np.log(perm[:, :k].mean(1) / perm[:, k:].mean(1))
    stat /= len(cells)
    return float((1 + np.sum(np.abs(stat) >= abs(observed) - tol)) / (draws + 1))


def _log_ratio(pooled: np.ndarray, safe_idx: tuple[int, ...]) -> float:
    mask = np.zeros(len(pooled), dtype=bool)
    mask[list(safe_idx)] = True
    return math.log(pooled[mask].mean() / pooled[~mask].mean())


def power(unit: list[float], n: int, effect: float) -> float:
    """Power of the two-sided 5% t test of a log ratio ``effect`` with ``n`` seeds per arm,
    where the estimate's variance components are ``v / n`` for each ``v`` of ``unit`` (one
    seed's), each with ``n - 1`` degrees of freedom (Satterthwaite's df over them)."""
    est = Estimate(0.0, tuple((v / n, n - 1.0) for v in unit))
    if est.se == 0:
        return 1.0
    df, nc = est.df, effect / est.se
    return two_sided_t_power(float(stats.t.ppf(0.975, df)), df, nc)


def two_sided_t_power(crit: float, df: float, nc: float) -> float:
    """``P(|T| > crit)`` for T noncentral t (``df``, ``nc``). scipy's ``nct`` returns NaN in a
    far tail (df = 1, nc = 80: ``nct.cdf(-crit)``), and a NaN compared with the target power is
    never below it; there the probability is integrated instead: with T = (Z + nc) / S and
    S = sqrt(V / df), V chi-squared, it is E[P(Z > crit S - nc) + P(Z < -crit S - nc)]."""
    value = float(stats.nct.sf(crit, df, nc) + stats.nct.cdf(-crit, df, nc))
    if math.isfinite(value):
        return value

    def given(v: float) -> float:
        s = math.sqrt(v / df)
        return (stats.norm.sf(crit * s - nc) + stats.norm.cdf(-crit * s - nc)) * stats.chi2.pdf(
            v, df
        )

    from scipy import integrate

    return float(integrate.quad(given, 0.0, math.inf, limit=200)[0])


def seeds_needed(
    cells: list[tuple[np.ndarray, np.ndarray]], effect_pct: float, paired_design: bool
) -> int | None:
    """The fewest seeds per arm (at least 2) that detect a change of ``effect_pct`` with 80%
    power at the variance of ``cells``, in the design used; None above 100 000."""
    if not effect_pct or len(cells) == 0:
        return None
    k = len(cells)
    if any(min(len(plain), len(safe)) < SPREAD_SEEDS for plain, safe in cells):
        return None  # no variance from one seed
    unit = []  # per-seed variance components of the mean log ratio over tasks
    for plain, safe in cells:
        if paired_design:
            d = np.log(safe) - np.log(plain)
            unit.append(float(d.var(ddof=1)) / k**2)
        else:
            unit += [float(x.var(ddof=1) / x.mean() ** 2) / k**2 for x in (safe, plain)]
    if not all(math.isfinite(v) for v in unit):
        return None
    effect = math.log1p(effect_pct / 100)
    low, high = 2, 2
    while not power(unit, high, effect) >= POWER:  # a NaN is never enough
        low, high = high, high * 2
        if high > 100_000:
            return None
    while low < high:  # power rises with n: the first n that reaches it
        mid = (low + high) // 2
        if power(unit, mid, effect) >= POWER:
            high = mid
        else:
            low = mid + 1
    return low


def holm(p_values: list[float]) -> list[float]:
    """Holm's step-down adjustment (family-wise error), in the order given."""
    m = len(p_values)
    order = np.argsort(p_values)
    adjusted = np.empty(m)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p_values[i]))
        adjusted[i] = running
    return adjusted.tolist()


# --- the statistics of the report -----------------------------------------------------------


def prob_improvement(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """P(X > Y) + P(X = Y) / 2 between the last axes of ``x`` (..., n) and ``y`` (..., m): the
    Mann-Whitney U statistic over n * m, vectorised over leading (bootstrap) axes."""
    diff = x[..., :, None] - y[..., None, :]
    return ((diff > 0) + 0.5 * (diff == 0)).mean(axis=(-2, -1))


def iqm(x: np.ndarray) -> float:
    """Interquartile mean: the mean of the middle 50% of the values (``trim_mean(x, 0.25)``)."""
    return float(stats.trim_mean(np.asarray(x, dtype=float).ravel(), 0.25))


def paper_change(algo: str, task: str) -> float | None:
    """The paper's % change in Exp. Length for one of its tasks (Table 1), or (task "all") its
    mean over its four; None for a method or a task the paper did not run (a task with other
    environment arguments included): the paper's numbers only where the paper ran."""
    rows = PAPER_ROWS.get(algo)
    if rows is None:
        return None
    if task in PAPER_TABLE1:
        table = PAPER_TABLE1[task]
        return 100.0 * (table[rows[1]][1] / table[rows[0]][1] - 1)
    return exp_length_gains()[algo] if task == "all" else None


@dataclass
class Cell:
    """One task's Exp. Lengths without and with the safety model, and whether they are paired
    (the same seeds, every run sharing its random numbers across the arms): then aligned by
    seed."""

    task: str
    plain: np.ndarray
    safe: np.ndarray
    paired: bool
    cap: int = EPISODE_CAP  # the task's step cap, the scale of the IQM


def _shares_numbers(per_run: pd.DataFrame) -> pd.Series:
    """Which runs draw their seed's random numbers shared with the other arm (``crn``; a frame
    without the column, as one built by hand, shares none)."""
    return per_run["crn"] if "crn" in per_run else pd.Series(False, index=per_run.index)


def _cells(per_run: pd.DataFrame, algo: str) -> list[Cell]:
    crn = _shares_numbers(per_run)
    cells = []
    for task in sorted(per_run.task.unique()):
        g = per_run[(per_run.algo == algo) & (per_run.task == task)]
        plain, safe = g[~g.safety].set_index("seed"), g[g.safety].set_index("seed")
        if not (len(plain) and len(safe)):
            continue
        both = sorted(set(plain.index) & set(safe.index))
        is_paired = (
            len(both) == len(plain) == len(safe) >= SPREAD_SEEDS and bool(crn[g.index].all())
        )  # fmt: skip
        if is_paired:
            plain, safe = plain.loc[both], safe.loc[both]
            is_paired = not one_ratio(
                plain.exp_length.to_numpy(float), safe.exp_length.to_numpy(float)
            )
        cap = int(g.cap.iloc[0]) if "cap" in g else EPISODE_CAP  # runs.csv of an older safex
        cells.append(
            Cell(
                task,
                plain.exp_length.to_numpy(float),
                safe.exp_length.to_numpy(float),
                is_paired,
                cap,
            )
        )
    return cells


def waiting_runs(per_run: pd.DataFrame) -> pd.Series:
    """Which runs wait out of their task's comparison: where every run of an algorithm on a task
    shares its random numbers and some seed has finished both arms, a run whose other arm has
    not finished yet (a grid in progress) waits for it, so that one half-finished pair does not
    turn the task's design from paired to unpaired; the complete seeds are compared paired."""
    crn = _shares_numbers(per_run)
    waiting = pd.Series(False, index=per_run.index)
    for _, g in per_run.groupby(["algo", "task"]):
        both = set(g[g.safety].seed) & set(g[~g.safety].seed)
        if both and bool(crn[g.index].all()):
            waiting[g.index] = ~g.seed.isin(both)
    return waiting


def _resample(x: np.ndarray, n_boot: int, rng: np.random.Generator) -> np.ndarray:
    return x[rng.integers(0, len(x), (n_boot, len(x)))]


def cell_rng(seed: int, algo: str, task: str) -> np.random.Generator:
    """The bootstrap's random numbers for one algorithm-task cell: a stream of its own, from the
    seed and the cell's name (a stable digest, not Python's salted ``hash``), so that one cell's
    interval does not move when another cell gains a seed or a cell is added before it."""
    return np.random.default_rng([seed, zlib.crc32(f"{algo}/{task}".encode())])


def _seeds(cell: Cell) -> int:
    return min(len(cell.plain), len(cell.safe))


def _row(algo: str, task: str, cells: list[Cell], boots, paper, left_out: str = "") -> dict:
    boots_ratio, boots_poi = boots
    plains = np.concatenate([c.plain for c in cells])
    safes = np.concatenate([c.safe for c in cells])
    pairs = [(c.plain, c.safe) for c in cells]
    apart = combine([unpaired(p, s) for p, s in pairs])
    low, high = apart.interval()
    is_paired = all(c.paired for c in cells)
    row = {
        "algo": algo,
        "task": task,
        "tasks": len(cells),
        "seeds": min(_seeds(c) for c in cells),
        "seeds_max": max(_seeds(c) for c in cells),  # over tasks, the seeds may differ by task
        "left_out": left_out,  # an over-task row's tasks with too few seeds to pool
        "exp_length_plain": float(plains.mean()),
        "exp_length_safety": float(safes.mean()),
        "primary": "paired" if is_paired else "unpaired",
        "change_pct": pct(apart.value),
        "ci_low": low,
        "ci_high": high,
        "df": apart.df,
        "p_permutation": permutation_p(pairs),
        "welch_p": apart.p_value(),
        "paired_change_pct": math.nan,
        "paired_low": math.nan,
        "paired_high": math.nan,
        "paired_df": math.nan,
        "paired_p": math.nan,
        "correlation": math.nan,
        "boot_low": pct(float(np.percentile(boots_ratio, 2.5))),
        "boot_high": pct(float(np.percentile(boots_ratio, 97.5))),
        "prob_improvement": float(np.mean([prob_improvement(s, p) for p, s in pairs])),
        "poi_low": float(np.percentile(boots_poi, 2.5)),
        "poi_high": float(np.percentile(boots_poi, 97.5)),
        "iqm_plain": iqm(np.concatenate([c.plain / c.cap for c in cells])),
        "iqm_safety": iqm(np.concatenate([c.safe / c.cap for c in cells])),
        "paper_change_pct": paper,
        "seeds_needed": None if paper is None else seeds_needed(pairs, paper, is_paired),
    }
    if is_paired:
        together = combine([paired(p, s) for p, s in pairs])
        low, high = together.interval()
        row.update(
            paired_change_pct=pct(together.value),
            paired_low=low,
            paired_high=high,
            paired_df=together.df,
            paired_p=together.p_value(),
            correlation=float(np.mean([np.corrcoef(np.log(p), np.log(s))[0, 1] for p, s in pairs])),
        )
    return row


def primary(row: pd.Series) -> tuple[float, float, float]:
    """(change %, low, high) of the row's primary analysis."""
    if row.primary == "paired":
        return row.paired_change_pct, row.paired_low, row.paired_high
    return row.change_pct, row.ci_low, row.ci_high


def exploration_stats(per_run: pd.DataFrame, n_boot: int = 5000, seed: int = 0) -> pd.DataFrame:
    """One row per algorithm and task, and one per algorithm over its tasks (task 'all').

    The over-task row pools only the tasks with at least 2 seeds per variant, where it has
    any: a task with one seed has no spread, and pooling it would take the interval away from
    the tasks that have one (its ``left_out`` names the tasks left out). A run whose twin has
    not finished is left out (``waiting_runs``)."""
    rows = []
    per_run = per_run[~waiting_runs(per_run)]
    for algo in per_run.algo.unique():
        cells = _cells(per_run, algo)
        if not cells:
            continue
        boots = {}
        for cell in cells:
            rng = cell_rng(seed, algo, cell.task)
            pb, sb = _resample(cell.plain, n_boot, rng), _resample(cell.safe, n_boot, rng)
            boots[cell.task] = (np.log(sb.mean(1) / pb.mean(1)), prob_improvement(sb, pb))
            paper = paper_change(algo, cell.task)
            rows.append(_row(algo, cell.task, [cell], boots[cell.task], paper))
        pooled = [c for c in cells if _seeds(c) >= SPREAD_SEEDS] or cells
        papers = [paper_change(algo, c.task) for c in pooled]
        paper_all = None if None in papers else float(np.mean(papers))
        pooled_boots = tuple(np.mean([boots[c.task][i] for c in pooled], axis=0) for i in (0, 1))
        pooled_tasks = {c.task for c in pooled}
        left_out = ", ".join(c.task for c in cells if c.task not in pooled_tasks)
        rows.append(_row(algo, "all", pooled, pooled_boots, paper_all, left_out))
    return adjust(pd.DataFrame(rows))


def adjust(gain: pd.DataFrame) -> pd.DataFrame:
    """Add each row's primary p (the paired t test's, or Welch's, as its interval) and that p
    adjusted by Holm's method within its family: the per-task statements of every algorithm
    (the 12 of a whole Table 1) are one family, the over-task statements (one per algorithm)
    another. A row with one seed per variant makes no statement (it has no spread), so it is
    no member of a family; a p that cannot be computed at 2 seeds or more (no variance)
    counts as 1."""
    if gain.empty:
        return gain
    gain = gain.copy()
    gain["p_primary"] = np.where(gain.primary == "paired", gain.paired_p, gain.welch_p)
    gain["p_holm"], gain["holm_family"] = math.nan, 0
    testable = gain.seeds >= SPREAD_SEEDS
    for family in (testable & (gain.task != "all"), testable & (gain.task == "all")):
        if family.any():
            ps = gain.loc[family, "p_primary"].fillna(1.0).tolist()
            gain.loc[family, "p_holm"] = holm(ps)
            gain.loc[family, "holm_family"] = int(family.sum())
    return gain


def conclusion(row: pd.Series) -> str:
    """One sentence on what the data say for an algorithm (a row with task 'all'), in the
    words its primary analysis allows: a change is claimed only where its interval excludes 0
    and it survives Holm's adjustment over the algorithms reported."""
    name = label(row.algo, False)
    tasks = int(row.tasks)
    change, low, high = primary(row)
    how = (
        "paired by seed, t interval over seeds"
        if row.primary == "paired"
        else "Welch t interval of the ratio of means"
    )
    most = row.seeds_max
    seeds = f"{int(row.seeds)}{f' to {int(most)}' if most > row.seeds else ''} seed"
    seeds += f"{'s' if most != 1 else ''} per variant"
    if pd.isna(low) or pd.isna(high):  # one seed an arm: no spread, so no interval
        return (
            f"{name}: {change:+.1f}% in exploration length, with no interval ({tasks} "
            f"task{'s' if tasks > 1 else ''}, {seeds}: an interval needs at least 2)."
        )
    where = f"{tasks} task{'s' if tasks > 1 else ''}, {seeds}, {how}"
    if row.left_out:
        where += f"; {row.left_out} left out, with 1 seed per variant"
    interval = f"{change:+.1f}% [{low:+.1f}%, {high:+.1f}%]"
    paper = row.paper_change_pct
    paper_text = (
        "" if paper is None or pd.isna(paper) else f"the paper's {paper:+.1f}% (its Table 1)"
    )
    family = int(row.get("holm_family", 1) or 1)
    if family > 1 and (low > 0 or high < 0) and not row.p_holm < 0.05:
        text = (
            f"{name}: no change that survives Holm's adjustment over the {family} algorithms "
            f"(adjusted p = {row.p_holm:.3f}), {interval} ({where})"
        )
        if paper_text:
            outside = high < paper if paper > 0 else low > paper
            text += f"; {paper_text} is {'outside' if outside else 'inside'} the interval"
    elif low > 0:
        text = f"{name}: the safety model lengthens exploration, {interval} ({where})"
        if paper_text:
            text += f"; {paper_text} is {'inside' if high >= paper else 'above'} it"
    elif high < 0:
        text = f"{name}: the safety model shortens exploration, {interval} ({where})"
        if paper_text:
            text += f": the opposite of {paper_text}"
    else:
        text = f"{name}: no detectable change in exploration length, {interval} ({where})"
        if paper_text:
            outside = high < paper if paper > 0 else low > paper
            text += f"; {paper_text} is {'outside' if outside else 'inside'} the interval"
    needed = row.seeds_needed
    if not low > 0 and needed is not None and not pd.isna(needed):
        needed = int(needed)
        if needed <= row.seeds:
            text += (
                f"; at this variance {int(row.seeds)} seeds per variant would have detected a "
                f"change of the paper's size with 80% power (about {needed} suffice)"
            )
        else:
            text += (
                f"; detecting a change of the paper's size at this variance with 80% power "
                f"would take about {needed} seeds per variant"
            )
    return text + "."


def secondary_line(row: pd.Series) -> str:
    """An algorithm's fixed-sample interval over its tasks (a row with task 'all') as numbers,
    for an experiment whose decisions are a stopping rule's: no verb of a finding."""
    change, low, high = primary(row)
    design = "paired by seed" if row.primary == "paired" else "Welch"
    interval = (
        f"{change:+.1f}% (no interval: one seed)"
        if pd.isna(low) or pd.isna(high)
        else f"{change:+.1f}% [{low:+.1f}%, {high:+.1f}%]"
    )
    tasks = int(row.tasks)
    return (
        f"{label(row.algo, False)} over {tasks} task{'s' if tasks > 1 else ''}: {interval}, "
        f"fixed-sample 95% ({design}), secondary: it decides nothing."
    )


def per_task_claims(per_task: pd.DataFrame) -> str:
    """One sentence on the per-task statements (rows of one family): which changes survive
    Holm's adjustment over them. A row that adjust() put in no family (one seed per
    variant) makes no statement."""
    tested = per_task.holm_family > 0
    untested = int((~tested).sum())
    per_task = per_task[tested]
    m = len(per_task)
    if m == 0:
        return "Per task: no statement yet (every task has 1 seed per variant)."
    plural = "s" if m > 1 else ""
    head = f"Per task, Holm's adjustment over the {m} algorithm-task statement{plural}"
    head += f" ({untested} more, with 1 seed per variant, make none): " if untested else ": "
    survivors = per_task[per_task.p_holm < 0.05]
    if survivors.empty:
        return head + f"no change survives (smallest adjusted p = {per_task.p_holm.min():.3f})."
    claims = []
    for _, row in survivors.iterrows():
        change, low, high = primary(row)
        verb = "lengthens" if low > 0 else "shortens"
        claims.append(
            f"{label(row.algo, False)} on {row.task}: the safety model {verb} "
            f"exploration, {change:+.1f}% [{low:+.1f}%, {high:+.1f}%] "
            f"(adjusted p = {row.p_holm:.3f})"
        )
    rest = f"no other of the {m} survives" if len(survivors) < m else f"all {m} survive"
    return head + "; ".join(claims) + f"; {rest}."


# --- many arms against one baseline ------------------------------------------------------------


def compare_arms(baseline: pd.DataFrame, arms: dict[str, pd.DataFrame]) -> pd.DataFrame:
    """Each arm's change in Exp. Length against one baseline, adjusted for the many
    comparisons; the frames have ``seed``, ``exp_length`` and (optionally) ``crn``.

    When every arm shares its seeds' random numbers with the baseline (the same seeds, every
    run marked ``crn``), each arm is a paired t test of the per-seed log ratio, its p-value
    Holm-adjusted over the arms and its interval at the Bonferroni level (simultaneous);
    otherwise Dunnett's many-to-one test on log lengths gives the adjusted p-values
    (``scipy.stats.dunnett``) and simultaneous intervals of the differences of mean log
    lengths (``dunnett_critical``).
    """
    if len(baseline) < SPREAD_SEEDS or any(len(a) < SPREAD_SEEDS for a in arms.values()):
        raise ValueError(f"every arm and the baseline need at least {SPREAD_SEEDS} seeds")
    base = baseline.set_index("seed")

    def shares(arm: pd.DataFrame) -> bool:
        crn = bool(arm.get("crn", pd.Series(False)).all()) and bool(
            baseline.get("crn", pd.Series(False)).all()
        )
        return crn and set(arm.seed) == set(baseline.seed)

    paired_design = all(shares(a) for a in arms.values())
    rows = []
    if paired_design:
        raw, found = [], []
        for name, arm in arms.items():
            a = arm.set_index("seed").loc[base.index]
            x, y = base.exp_length.to_numpy(float), a.exp_length.to_numpy(float)
            est, method = (unpaired(x, y), "welch") if one_ratio(x, y) else (paired(x, y), "paired")
            raw.append(est.p_value())
            found.append((name, a, est, method))
        level = 1 - (1 - LEVEL) / len(arms)
        for (name, a, est, method), p_adj in zip(found, holm(raw), strict=True):
            low, high = est.interval(level)
            rows.append(_arm_row(name, a, base, pct(est.value), low, high, p_adj, method))
    else:
        logs = [np.log(a.exp_length.to_numpy(float)) for a in arms.values()]
        control = np.log(base.exp_length.to_numpy(float))
        result = stats.dunnett(*logs, control=control, random_state=0)
        groups = [control, *logs]
        df = sum(len(g) for g in groups) - len(groups)
        s2 = sum(float(((g - g.mean()) ** 2).sum()) for g in groups) / df  # pooled, as Dunnett's
        c = dunnett_critical([len(g) for g in logs], len(control), df)
        for k, (name, arm) in enumerate(arms.items()):
            diff = float(logs[k].mean() - control.mean())
            half = c * math.sqrt(s2 * (1 / len(logs[k]) + 1 / len(control)))
            low, high = pct(diff - half), pct(diff + half)
            rows.append(
                _arm_row(name, arm, base, pct(diff), low, high, float(result.pvalue[k]), "dunnett")
            )
    return pd.DataFrame(rows)


def dunnett_critical(
    arm_seeds: list[int], control_seeds: int, df: float, level: float = LEVEL
) -> float:
    """The two-sided critical value ``c`` of Dunnett's many-to-one test: the probability that
    all k arms' ``|t_i|`` against one control stay below ``c`` is ``level``, the ``t_i``
    correlated through the shared control (``rho_ij = sqrt(n_i n_j / ((n_i + n_0)(n_j + n_0)))``).

    ``scipy.stats.dunnett``'s intervals minimise a noisy objective and may stop at about 94.9%
    where they say 95% (it warns); here the multivariate t integral is evaluated on one fixed
    set of quasi-random points, a smooth function of ``c``, so Brent's root finder converges
    (Dunnett's (1964) two-decimal tables within 0.006; tests/test_stats.py)."""
    if len(arm_seeds) == 1:
        return float(stats.t.ppf(0.5 + level / 2, df))
    lam = np.sqrt(np.asarray(arm_seeds, float) / (np.asarray(arm_seeds, float) + control_seeds))
    rho = np.outer(lam, lam)
    np.fill_diagonal(rho, 1.0)
    joint = stats.multivariate_t(shape=rho, df=df)
    points = 20_000 * len(arm_seeds)

    def covered(c: float) -> float:
        edge = np.full(len(arm_seeds), c)
        return joint.cdf(edge, lower_limit=-edge, maxpts=points, random_state=0) - level

    return float(optimize.brentq(covered, 1.0, 50.0, xtol=1e-6))


def _arm_row(name, arm, base, change, low, high, p_adjusted, method) -> dict:
    return {
        "arm": name,
        "seeds": len(arm),
        "baseline_seeds": len(base),
        "exp_length_baseline": float(base.exp_length.mean()),
        "exp_length_arm": float(arm.exp_length.mean()),
        "change_pct": change,
        "low": low,
        "high": high,
        "p_adjusted": p_adjusted,
        "method": method,
    }
