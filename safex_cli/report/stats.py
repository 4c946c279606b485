"""Does the safety model lengthen exploration? Interval estimates over seeds that can tell.

Following Agarwal et al. (2021), "Deep RL at the Edge of the Statistical Precipice", for each
algorithm, per task and over all tasks:

- **change**: the % change in mean Exp. Length with the enhancement (over tasks: the mean of the
  per-task changes, as the paper's own figure), with a 95% *stratified* bootstrap interval:
  each replicate resamples the seeds of each (task, variant) cell with replacement;
- **probability of improvement**: P(Exp. Length with > without), for a seed drawn from each,
  ties counting one half (the Mann-Whitney U statistic over n x m), averaged over tasks, with
  the same bootstrap;
- **IQM**: the interquartile mean of Exp. Length / C (C = 500, the cap, so tasks share a scale)
  over every run of a variant, with and without;
- **seeds needed**: how many seeds per variant would detect the paper's change at the variance
  seen here (two-sided 5% test, 80% power, normal approximation): ``n * ((z_0.975 + z_0.8) *
  se / effect)^2`` for ``n`` seeds giving the bootstrap standard error ``se``, and never fewer
  than 2, the fewest that show a variance at all.

The library ``rliable`` computes the same estimates, but it does not work with the pinned stack
(its bootstrap dependency ``arch`` breaks on pandas 3), so they are written out here with numpy
and ``scipy.stats``.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
from scipy import stats

from safex_cli.envs import EPISODE_CAP
from safex_cli.report.paper import PAPER_ROWS, PAPER_TABLE1, exp_length_gains

POWER_Z = stats.norm.ppf(0.975) + stats.norm.ppf(0.8)  # two-sided 5% test, 80% power


def prob_improvement(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """P(X > Y) + P(X = Y) / 2 between the last axes of ``x`` (..., n) and ``y`` (..., m): the
    Mann-Whitney U statistic over n * m, vectorised over leading (bootstrap) axes."""
    diff = x[..., :, None] - y[..., None, :]
    return ((diff > 0) + 0.5 * (diff == 0)).mean(axis=(-2, -1))


def iqm(x: np.ndarray) -> float:
    """Interquartile mean: the mean of the middle 50% of the values (``trim_mean(x, 0.25)``)."""
    return float(stats.trim_mean(np.asarray(x, dtype=float).ravel(), 0.25))


def paper_change(algo: str, task: str) -> float | None:
    """The paper's % change in Exp. Length for one task (Table 1), or its mean over tasks."""
    rows = PAPER_ROWS.get(algo)
    if rows is None:
        return None
    if task in PAPER_TABLE1:
        table = PAPER_TABLE1[task]
        return 100.0 * (table[rows[1]][1] / table[rows[0]][1] - 1)
    return exp_length_gains()[algo]


def _cells(per_run: pd.DataFrame, algo: str) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(task, Exp. Lengths without, with) for each task where the algorithm has both."""
    cells = []
    for task in sorted(per_run.task.unique()):
        g = per_run[(per_run.algo == algo) & (per_run.task == task)]
        plain = g[~g.safety].exp_length.to_numpy(dtype=float)
        safe = g[g.safety].exp_length.to_numpy(dtype=float)
        if len(plain) and len(safe):
            cells.append((task, plain, safe))
    return cells


def _resample(x: np.ndarray, n_boot: int, rng: np.random.Generator) -> np.ndarray:
    return x[rng.integers(0, len(x), (n_boot, len(x)))]


def _row(algo, task, cells, boots_change, boots_poi, paper) -> dict:
    plains = np.concatenate([p for _, p, _ in cells])
    safes = np.concatenate([s for _, _, s in cells])
    change = float(np.mean([100 * (s.mean() / p.mean() - 1) for _, p, s in cells]))
    seeds = min(min(len(p), len(s)) for _, p, s in cells)
    se = float(boots_change.std(ddof=1))
    needed = None
    if paper is not None and paper != 0 and se > 0:
        needed = max(2, math.ceil(seeds * (POWER_Z * se / abs(paper)) ** 2))
    return {
        "algo": algo,
        "task": task,
        "tasks": len(cells),
        "seeds": seeds,
        "exp_length_plain": float(plains.mean()),
        "exp_length_safety": float(safes.mean()),
        "change_pct": change,
        "ci_low": float(np.percentile(boots_change, 2.5)),
        "ci_high": float(np.percentile(boots_change, 97.5)),
        "prob_improvement": float(np.mean([prob_improvement(s, p) for _, p, s in cells])),
        "poi_low": float(np.percentile(boots_poi, 2.5)),
        "poi_high": float(np.percentile(boots_poi, 97.5)),
        "iqm_plain": iqm(plains / EPISODE_CAP),
        "iqm_safety": iqm(safes / EPISODE_CAP),
        "paper_change_pct": paper,
        "seeds_needed": needed,
    }


def exploration_stats(per_run: pd.DataFrame, n_boot: int = 5000, seed: int = 0) -> pd.DataFrame:
    """One row per algorithm and task, and one per algorithm over all its tasks (task 'all')."""
    rng = np.random.default_rng(seed)
    rows = []
    for algo in per_run.algo.unique():
        cells = _cells(per_run, algo)
        if not cells:
            continue
        change_sum, poi_sum = np.zeros(n_boot), np.zeros(n_boot)
        for task, plain, safe in cells:
            pb, sb = _resample(plain, n_boot, rng), _resample(safe, n_boot, rng)
            change = 100 * (sb.mean(1) / pb.mean(1) - 1)
            poi = prob_improvement(sb, pb)
            change_sum += change
            poi_sum += poi
            paper = paper_change(algo, task)
            rows.append(_row(algo, task, [(task, plain, safe)], change, poi, paper))
        papers = [paper_change(algo, t) for t, _, _ in cells]
        paper_all = None if None in papers else float(np.mean(papers))
        rows.append(
            _row(algo, "all", cells, change_sum / len(cells), poi_sum / len(cells), paper_all)
        )
    return pd.DataFrame(rows)


NAMES = {"sac": "SAC", "proto": "Proto", "l2e": "L2E"}


def conclusion(row: pd.Series) -> str:
    """One sentence on what the data say for an algorithm (a row with task 'all')."""
    name = NAMES.get(row.algo, row.algo)
    tasks = int(row.tasks)
    where = f"{tasks} task{'s' if tasks > 1 else ''}, {int(row.seeds)} seeds per variant"
    interval = f"{row.change_pct:+.1f}% [{row.ci_low:+.1f}%, {row.ci_high:+.1f}%]"
    paper = row.paper_change_pct
    paper_text = (
        "" if paper is None or pd.isna(paper) else f"the paper's {paper:+.1f}% (its Table 1)"
    )
    if row.ci_low > 0:
        text = f"{name}: the safety model lengthens exploration, {interval} ({where})"
        if paper_text:
            text += f"; {paper_text} is {'inside' if row.ci_high >= paper else 'above'} it"
    elif row.ci_high < 0:
        text = f"{name}: the safety model shortens exploration, {interval} ({where})"
        if paper_text:
            text += f": the opposite of {paper_text}"
    else:
        text = f"{name}: no detectable change in exploration length, {interval} ({where})"
        if paper_text:
            outside = row.ci_high < paper if paper > 0 else row.ci_low > paper
            text += f"; {paper_text} is {'outside' if outside else 'inside'} the interval"
    needed = row.seeds_needed
    if not row.ci_low > 0 and needed is not None and not pd.isna(needed):
        needed = int(needed)
        if needed <= row.seeds:
            text += (
                f"; at this variance {int(row.seeds)} seeds per variant would have detected a "
                f"change of the paper's size (about {needed} suffice)"
            )
        else:
            text += (
                f"; detecting a change of the paper's size at this variance would take about "
                f"{needed} seeds per variant"
            )
    if row.seeds < 5:  # a percentile bootstrap over 2-4 seeds has few distinct resamples
        text += f"; with {int(row.seeds)} seeds per variant the interval is too narrow to trust"
    return text + "."
