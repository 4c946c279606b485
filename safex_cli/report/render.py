"""Table 1 (Markdown, LaTeX, CSV), Figures 2-3 (PNG, PDF) and report.md from a results folder."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from safex_cli import algorithms
from safex_cli.algorithms import colour, rows
from safex_cli.errors import SafexError, did_you_mean
from safex_cli.files import atomic_write, replacing, staged
from safex_cli.report.cells import write_cell_pages
from safex_cli.report.machines import LOST_FILE, provenance_lines, sitting_lines
from safex_cli.report.metrics import (
    Run,
    bootstrap_mean_ci,
    find_runs,
    per_run_table,
    summary_table,
)
from safex_cli.report.paper import IDP_NOTE, PAPER_TABLE1, PAPER_TEXT_GAIN, exp_length_gains
from safex_cli.report.replays import replay_lines
from safex_cli.report.sequential import (
    FIXED_SAMPLE_HEADING,
    FIXED_SAMPLE_NOTE,
    RULE_FILE,
    StoppingRule,
    cell_looks,
    decision_lines,
    decision_row,
    look_at,
    margin_holds_paper,
    over_tasks,
    read_rule,
)
from safex_cli.report.stats import (
    SPREAD_SEEDS,
    compare_arms,
    conclusion,
    exploration_stats,
    paper_change,
    per_task_claims,
    primary,
    secondary_line,
    waiting_runs,
)
from safex_cli.report.summary import results_lines
from safex_cli.rounds import ROUNDS_FILE
from safex_cli.storage import REPORTED
from safex_cli.tasks import TASKS

COLUMNS = [
    ("acc_reward", "Acc Reward"),
    ("exp_length", "Exp. Length"),
    ("task_length", "Task Length"),
]
FLOAT = "%.10g"  # CSV digits: a last-bit difference of a sum does not change a published file


def _mean_sd(row: pd.Series, metric: str, pm: str = " ± ") -> str:
    """'250 ± 71'; one seed has no spread to print, so its mean stands alone (the seeds column
    says 1)."""
    mean = f"{row[f'{metric}_mean']:.0f}"
    return mean if row.seeds < SPREAD_SEEDS else f"{mean}{pm}{row[f'{metric}_std']:.0f}"


def _cell(row: pd.Series, metric: str) -> str:
    if np.isnan(row[f"{metric}_mean"]):  # no task phase played (phases = explore)
        return "not played"
    return _mean_sd(row, metric)


def task_order(present) -> list[str]:
    """The tasks in ``present``, those of ``tasks.TASKS`` first in its order (the paper's
    Table 1), then any other, sorted."""
    present = set(present)
    return [t for t in TASKS if t in present] + sorted(present - set(TASKS))


def _tasks(summary: pd.DataFrame) -> list[str]:
    return task_order(summary.task.unique())


def table_markdown(summary: pd.DataFrame, compare_paper: bool = False) -> str:
    lines = []
    for task in _tasks(summary):
        t = summary[summary.task == task]
        head = ["", *[name for _, name in COLUMNS], "seeds"]
        if compare_paper and task in PAPER_TABLE1:
            head += [f"paper {name}" for _, name in COLUMNS]
        lines += [f"**{task}**", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for algo, safety, label in rows(summary.algo):
            r = t[(t.algo == algo) & (t.safety == safety)]
            if r.empty:
                cells = ["—"] * len(COLUMNS) + ["0"]
            else:
                r = r.iloc[0]
                cells = [_cell(r, m) for m, _ in COLUMNS] + [str(int(r.seeds))]
            if compare_paper and task in PAPER_TABLE1:
                paper = PAPER_TABLE1[task].get(label)
                cells += [f"{v:.0f}" for v in paper] if paper else ["—"] * len(COLUMNS)
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def table_latex(summary: pd.DataFrame) -> str:
    tasks = _tasks(summary)
    cols = "l" + "rrr" * len(tasks)
    out = [r"\begin{tabular}{" + cols + "}", r"\toprule"]
    out.append(" & " + " & ".join(rf"\multicolumn{{3}}{{c}}{{{t}}}" for t in tasks) + r" \\")
    out.append(" & " + " & ".join(n for _ in tasks for _, n in COLUMNS) + r" \\")
    out.append(r"\midrule")
    for algo, safety, label in rows(summary.algo):
        cells = []
        for task in tasks:
            r = summary[
                (summary.task == task) & (summary.algo == algo) & (summary.safety == safety)
            ]
            for m, _ in COLUMNS:
                cells.append(
                    "--"
                    if r.empty or np.isnan(r.iloc[0][f"{m}_mean"])
                    else "$" + _mean_sd(r.iloc[0], m, r" \pm ") + "$"
                )
        out.append(label + " & " + " & ".join(cells) + r" \\")
    out += [r"\bottomrule", r"\end{tabular}", ""]
    return "\n".join(out)


def curves(runs: list[Run], column: str, window: int) -> dict:
    """{task: {(algo, safety): (episodes, mean, lo, hi, n_seeds, switch)}} smoothed per seed."""
    out: dict = {}
    groups: dict = {}
    for r in runs:
        groups.setdefault((r.task, r.algo, r.safety), []).append(r)
    for (task, algo, safety), rs in groups.items():
        n = min(len(r.log) for r in rs)
        if n == 0:
            continue
        data = np.stack([r.log[column].to_numpy(dtype=float)[:n] for r in rs])
        smooth = pd.DataFrame(data.T).rolling(window, min_periods=1).mean().to_numpy().T
        lo, hi = bootstrap_mean_ci(smooth)
        out.setdefault(task, {})[(algo, safety)] = (
            np.arange(n),
            smooth.mean(0),
            lo,
            hi,
            len(rs),
            rs[0].episodes_per_phase,
        )
    return out


def figure(
    runs: list[Run], column: str, ylabel: str, title: str, path: Path, window: int
) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = curves(runs, column, window)
    tasks = task_order(data)
    fig, axes = plt.subplots(1, len(tasks), figsize=(max(6.5, 5 * len(tasks)), 4.2), squeeze=False)
    for ax, task in zip(axes[0], tasks, strict=True):
        switch = None
        order = [(a, s) for a, s, _ in rows(a for a, _ in data[task]) if (a, s) in data[task]]
        for algo, safety in order:
            x, mean, lo, hi, n, phase_len = data[task][(algo, safety)]
            switch = phase_len
            style = "-" if safety else "--"
            name = f"{algorithms.label(algo, safety)} (n={n})"
            ax.plot(x, mean, style, color=colour(algo), label=name, lw=1.4)
            ax.fill_between(x, lo, hi, color=colour(algo), alpha=0.15, lw=0)
        if switch is not None:
            ax.axvline(switch, color="k", lw=0.8, ls=":")
            ax.text(switch, ax.get_ylim()[1], " task phase", va="top", fontsize=8)
        ax.set(title=task, xlabel="episode", ylabel=ylabel)
        ax.legend(fontsize=7)
    fig.suptitle(
        f"{title}\nmean over seeds, smoothed over {window} episodes, "
        "shaded: 95% bootstrap interval",
        fontsize=10,
    )
    fig.tight_layout()
    return _save(fig, path)


DECISION_COLOURS = {  # a row's colour in effects.png: what its interval lets a sentence claim
    "a change": "tab:red",
    "equivalent": "tab:green",
    "the paper's change excluded": "tab:blue",
    "undecided": "tab:gray",
    "no detectable change": "tab:gray",
}


def _over_tasks(row: pd.Series) -> str:
    text = f"over {int(row.tasks)} task{'s' if row.tasks != 1 else ''}"
    return text + (f" ({row.left_out} left out)" if row.left_out else "")


def effects_figure(gain: pd.DataFrame, decisions: dict[str, str], path: Path) -> list[Path]:
    """``effects.png``: a forest plot of the change in Exp. Length, a row per algorithm and task
    and one per algorithm over its tasks; each row's primary interval, the paper's change as a
    marker, 0 as a line, the row's decision as its colour. ``decisions``: the stopping rule's,
    by ``algo/task`` (an experiment in rounds, its sequential intervals too); otherwise a row is
    "a change" where its interval excludes 0 and its Holm-adjusted p is below 0.05, else "no
    detectable change"."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    rows_ = []
    present = set(gain.algo)
    order = [a for a in algorithms.REGISTRY if a in present] + sorted(
        present - set(algorithms.REGISTRY)
    )
    for algo in order:
        part = gain[gain.algo == algo]
        for _, row in pd.concat([part[part.task != "all"], part[part.task == "all"]]).iterrows():
            change, low, high = primary(row)
            cell = f"{algo}/{row.task}"
            if cell in decisions:
                decision, (change, low, high) = decisions[cell]
            else:
                claimed = (low > 0 or high < 0) and row.p_holm < 0.05
                decision = "a change" if claimed else "no detectable change"
            name = f"{algorithms.label(algo, False)}, " + (
                _over_tasks(row) if row.task == "all" else row.task
            )
            rows_.append((name, change, low, high, row.paper_change_pct, decision))
    fig, ax = plt.subplots(figsize=(7.5, 0.42 * len(rows_) + 1.6))
    to_x = lambda pct: np.log1p(np.asarray(pct, dtype=float) / 100)  # noqa: E731
    for y, (_, change, low, high, paper, decision) in enumerate(reversed(rows_)):
        colour_ = DECISION_COLOURS.get(decision, "k")
        ax.plot(to_x([low, high]), [y, y], color=colour_, lw=2.2)
        ax.plot(to_x(change), y, "o", color=colour_, ms=6)
        if paper is not None and np.isfinite(paper):
            ax.plot(to_x(paper), y, "x", color="k", ms=7, mew=1.6)
    ax.axvline(0.0, color="k", lw=0.8)
    ax.set_yticks(range(len(rows_)), [r[0] for r in reversed(rows_)], fontsize=8)
    ticks = np.array([-50, -25, 0, 25, 50, 100, 200])
    ax.set_xticks(to_x(ticks), [f"{t:+d}%" if t else "0%" for t in ticks])
    ax.set_xlabel("change in Exp. Length with the safety model (log scale), 95% interval")
    present = dict.fromkeys(r[5] for r in rows_)
    handles = [Line2D([], [], color=DECISION_COLOURS.get(d, "k"), lw=2.2, label=d) for d in present]
    handles.append(Line2D([], [], color="k", marker="x", ls="", label="the paper's change"))
    ax.legend(handles=handles, fontsize=7, loc="lower right")
    ax.set_title("Does the safety model lengthen exploration?", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def scalar_curves(runs: list[Run], tag: str) -> dict:
    """{task: {(algo, safety): (steps, mean, lo, hi, n_seeds)}} of a training scalar, over the
    steps every seed of the row logged it at."""
    groups: dict = {}
    for r in runs:
        table = r.scalars
        if table is not None and tag in table:
            series = table.set_index("step")[tag].dropna()
            groups.setdefault((r.task, r.algo, r.safety), []).append(series)
    out: dict = {}
    for (task, algo, safety), series in groups.items():
        data = pd.concat(series, axis=1, join="inner")
        if data.empty:
            continue
        values = data.to_numpy(dtype=float).T  # (seeds, steps)
        lo, hi = bootstrap_mean_ci(values)
        out.setdefault(task, {})[(algo, safety)] = (
            data.index.to_numpy(),
            values.mean(0),
            lo,
            hi,
            len(series),
        )
    return out


def scalar_tags(runs: list[Run]) -> set[str]:
    """The training scalars that the runs' ``scalars.csv`` hold."""
    return {t for r in runs if r.scalars is not None for t in r.scalars.columns if t != "step"}


def scalar_figure(data: dict, tag: str, path: Path) -> list[Path]:
    """A training scalar's curves (:func:`scalar_curves`) against environment steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = task_order(data)
    fig, axes = plt.subplots(1, len(tasks), figsize=(max(6.5, 5 * len(tasks)), 4.2), squeeze=False)
    for ax, task in zip(axes[0], tasks, strict=True):
        order = [(a, s) for a, s, _ in rows(a for a, _ in data[task]) if (a, s) in data[task]]
        for algo, safety in order:
            x, mean, lo, hi, n = data[task][(algo, safety)]
            name = f"{algorithms.label(algo, safety)} (n={n})"
            ax.plot(x, mean, "-" if safety else "--", color=colour(algo), label=name, lw=1.4)
            ax.fill_between(x, lo, hi, color=colour(algo), alpha=0.15, lw=0)
        ax.set(title=task, xlabel="environment step", ylabel=tag)
        ax.legend(fontsize=7)
    fig.suptitle(f"{tag}: mean over seeds, shaded: 95% bootstrap interval", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def _save(fig, path: Path) -> list[Path]:
    """The figure as PNG and PDF, each under a temporary name first; closed whatever happens."""
    import matplotlib.pyplot as plt

    written = []
    try:
        for ext in ("png", "pdf"):
            target = path.with_suffix(f".{ext}")
            with replacing(target, target.with_name(target.stem + f".tmp.{ext}")) as w:
                fig.savefig(w.tmp, dpi=110)
            written.append(target)
    finally:
        plt.close(fig)
    return written


def _pct(v) -> str:
    return "" if v is None or pd.isna(v) else f"{v:+.1f}%"


def _change(est: float, low: float, high: float) -> str:
    """'+5.0% [-1.2%, +11.9%]', or the estimate alone where one seed gives no interval."""
    if pd.isna(low) or pd.isna(high):
        return f"{est:+.1f}% [no interval]"
    return f"{est:+.1f}% [{low:+.1f}%, {high:+.1f}%]"


def _p(v: float) -> str:
    return "-" if pd.isna(v) else f"{v:.3f}"


def stats_lines(
    gain: pd.DataFrame, compare_paper: bool = False, findings: bool = True
) -> list[str]:
    """The conclusions, one sentence per algorithm, then the statistics behind them; without
    ``findings`` (an experiment under a stopping rule, whose decisions are the rule's), the
    same intervals as numbers, labelled secondary, and no sentence that states a finding."""
    if gain.empty:
        return ["No algorithm has runs both with and without the safety model.", ""]
    overall = gain[gain.task == "all"]
    per_task = gain[gain.task != "all"]
    if findings:
        lines = [f"- {conclusion(row)}" for _, row in overall.iterrows()]
        if len(per_task) > 1:
            lines.append(f"- {per_task_claims(per_task)}")
    else:
        lines = [f"- {secondary_line(row)}" for _, row in overall.iterrows()]
        tested = per_task[per_task.holm_family > 0]
        if len(tested) > 1:
            lines.append(
                f"- Per task, the smallest of the {len(tested)} Holm-adjusted p-values: "
                f"{tested.p_holm.min():.3f} (secondary)."
            )
    lines += [
        "",
        "| algorithm | task | Exp. Length without -> with | change [95% CI] | permutation p "
        "| paired: change [95% CI], correlation | bootstrap 95% | P(improvement) [95% CI] "
        "| IQM of length / step cap, without -> with | seeds | paper | seeds needed "
        "| primary p [Holm] |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for _, g in gain.iterrows():
        needed = "" if g.seeds_needed is None or pd.isna(g.seeds_needed) else int(g.seeds_needed)
        pairs = ""
        if g.primary == "paired":
            pairs = (
                f"**{_change(g.paired_change_pct, g.paired_low, g.paired_high)}**, "
                f"r = {g.correlation:.2f}"
            )
        unpaired = _change(g.change_pct, g.ci_low, g.ci_high)
        if g.primary == "unpaired":
            unpaired = f"**{unpaired}**"
        lines.append(
            f"| {g.algo} | {g.task} | {g.exp_length_plain:.1f} -> {g.exp_length_safety:.1f} "
            f"| {unpaired} | {g.p_permutation:.3f} | {pairs} "
            f"| [{g.boot_low:+.1f}%, {g.boot_high:+.1f}%] "
            f"| {g.prob_improvement:.2f} [{g.poi_low:.2f}, {g.poi_high:.2f}] "
            f"| {g.iqm_plain:.3f} -> {g.iqm_safety:.3f} | {int(g.seeds)} "
            f"| {_pct(g.paper_change_pct)} | {needed} | {_p(g.p_primary)} [{_p(g.p_holm)}] |"
        )
    lines += [
        "",
        "The primary analysis is in bold (docs/statistics.md says why). Change: % change of "
        "the mean Exp. Length with the safety model, from the log of the ratio of means, with "
        "a Welch t interval (delta-method standard error, Satterthwaite's degrees of freedom); "
        "over tasks, the mean of the per-task log ratios. Permutation p: two-sided, arm labels "
        "permuted within each task (exact, or 20 000 seeded draws). Paired: where both arms "
        "of every seed share their random numbers (and the seeds' ratios are not all one, "
        "where its interval would be a point), the mean per-seed log ratio with a t "
        "interval over seeds, and the correlation of the arms' log lengths. Bootstrap: the "
        "95% percentile bootstrap of the ratio (5000 replicates, seeds resampled within each "
        "task and arm), which covers less than 95% at 5 seeds. P(improvement): the chance "
        "that a seed with the safety model explores longer than one without (ties count "
        "half), averaged over tasks. IQM: interquartile mean over runs. Paper: its Table 1. "
        "Seeds needed: per arm, to detect the paper's change at this variance with 80% power "
        "in a two-sided 5% t test of the design used (noncentral t). Primary p: the two-sided "
        "p of the primary analysis (the paired t test, or Welch's); in brackets adjusted by "
        "Holm's method over the per-task statements of every algorithm reported, or over the "
        "over-task statements (one per algorithm); a change is claimed only where it is below "
        "0.05.",
        "",
    ]
    if compare_paper:
        paper_gain = exp_length_gains()
        lines += [
            "| algorithm | paper's Table 1, mean over its 4 tasks | paper's text |",
            "|---|---|---|",
            *[
                f"| {a} | {_pct(paper_gain.get(a))} | {_pct(PAPER_TEXT_GAIN.get(a))} |"
                for a in overall.algo
            ],
            "",
            "The paper's text says +55% for SAC and Proto and +6% for L2E; its Table 1 gives "
            "+55.4%, +6.0% and +55.1%: the text swaps Proto and L2E.",
            "",
        ]
    return lines


def degenerate_lines(per_run: pd.DataFrame) -> list[str]:
    """A sentence for each algorithm and task whose arms both played every exploration episode
    to the step cap: their change is 0 by construction, and says nothing of the shaping."""
    lines = []
    for (task, algo), g in per_run.groupby(["task", "algo"], sort=False):
        if g.safety.nunique() == 2 and (g.exp_length >= g.cap).all():
            lines.append(
                f"- {algorithms.label(algo, False)} on {task}: every exploration episode of both "
                f"arms reached the step cap of {int(g.cap.iloc[0])}, so the change is 0 by "
                "construction: the task cannot tell the arms apart."
            )
    return [*lines, ""] if lines else []


def shaping_lines(runs: list[Run]) -> list[str]:
    """The sentence that names how the +safety runs shaped their reward (``shaping.form``)."""
    from safex_cli.config import SHAPING_FORMS

    forms = pd.Series([r.shaping for r in runs if r.safety], dtype=object).value_counts()
    if forms.empty:
        return []
    said = [
        f"{SHAPING_FORMS[form][1]} ({SHAPING_FORMS[form][0]}, shaping.form={form}) in {n} run"
        + ("s" if n > 1 else "")
        for form, n in forms.items()
    ]
    return ["The +safety runs shape the reward by " + "; ".join(said) + ".", ""]


@dataclass
class Report:
    files: dict[str, Path]  # what was written, by name
    notes: list[str]  # runs left out (unfinished, unreadable) and rows with no run


def make_report(
    results: Path,
    out: Path | None = None,
    compare_paper: bool = False,
    window: int = 10,
    scalars: list[str] | None = None,
    name: str | None = None,
    keep_runs: bool = False,
    figures: bool = True,
    models: Path | None = None,
    replays: Path | None = None,
) -> Report:
    """Render everything for the runs under ``results``; plus a figure of each training scalar
    in ``scalars`` (tags of ``scalars.csv``); without ``figures``, the tables alone.
    ``results`` may be a storage URI: its runs' logs are fetched first, and the report goes to
    ``out`` (default ``./report``). With ``keep_runs``, each finished run's files that a report
    reads (``storage.REPORTED``) are copied under ``out/runs/`` in their layout, so that ``out``
    holds what regenerates its tables and figures. ``models``: the experiment's pretrained models
    (``<task>/safety.pt``), whose label ranges the cell pages read. ``replays``: published runs
    whose exploration phase these runs play again, checked episode for episode
    (``replays.replay_lines``)."""
    from safex_cli.storage import is_uri

    if is_uri(str(results)):
        return _report_from_storage(
            str(results), out, compare_paper, window, scalars, keep_runs, figures, models, replays
        )
    results = Path(results)
    if not results.is_dir():
        raise SafexError(f"{results} is not a folder of runs.")
    runs, notes = find_runs(results)
    if not runs:
        raise SafexError(
            f"{name or results} holds no finished run (config.json, episodes.csv, and done or "
            "explored)."
        )
    scalar_data = {tag: scalar_curves(runs, tag) for tag in scalars or []}
    for tag, data in scalar_data.items():
        if not data:
            raise SafexError(
                f"No run under {results} has the training scalar '{tag}' in its scalars.csv"
                f"{did_you_mean(tag, scalar_tags(runs))} (tags such as losses/critic, "
                "losses/alpha, explore/intrinsic_mean)."
            )
    final = Path(out) if out is not None else results / "report"
    copies = _run_copies(results, runs, final / "runs", name or str(results)) if keep_runs else {}
    with staged(final) as stage:  # every output, or none: each goes into place once all are whole
        staged_copies = {src: stage / dst.relative_to(final) for src, dst in copies.items()}
        report = _render(
            results, runs, notes, stage, compare_paper, window, scalars, scalar_data, name,
            keep_runs, figures, staged_copies, models, replays,
        )  # fmt: skip
    report.files = {k: final / Path(p).relative_to(stage) for k, p in report.files.items()}
    return report


def _render(
    results, runs, notes, out, compare_paper, window, scalars, scalar_data, name, keep_runs,
    figures, copies, models, replays,
) -> Report:  # fmt: skip
    """make_report's outputs for runs already read and checked, written under ``out``."""
    for source, dest in copies.items():
        dest.mkdir(parents=True, exist_ok=True)
        for file in REPORTED:
            if (source / file).exists():  # scalars.csv: only where the run logged scalars
                atomic_write(dest / file, (source / file).read_bytes())
    per_run = per_run_table(runs)
    summary = summary_table(per_run)
    gain = exploration_stats(per_run)
    rule = read_rule(results)  # an experiment in rounds misses only its declared cells
    notes += _missing_notes(per_run, summary, rule)
    md = table_markdown(summary, compare_paper)
    files = _write_tables(out, md, summary, per_run, gain)
    looks = cell_looks(rule, per_run, paper_change) if rule is not None else {}
    every = {**looks, **(over_tasks(rule, looks) if rule is not None else {})}
    if figures:  # the effects figure draws exploration lengths: decisions on a cost are not its
        drawn_looks = every if rule is None or not rule.asks_cost else {}
        files.update(_draw(out, runs, gain, drawn_looks, scalar_data, window))
    gain_lines = stats_lines(gain, compare_paper, findings=rule is None)
    gain_lines += degenerate_lines(per_run)
    report = _head_lines(name or str(results), runs, md, compare_paper, summary, rule, gain_lines)
    pages = []
    if rule is not None:  # an experiment run in rounds: its rule's decisions, its rule kept
        report += decision_lines(rule, looks, paper_change)
        pages = write_cell_pages(runs, rule, looks, out, models)
        report += ["Each cell's page: " + ", ".join(
            f"[{p.stem}](cells/{p.name})" for p in pages) + ".", ""]  # fmt: skip
    for record in (RULE_FILE, ROUNDS_FILE, LOST_FILE):  # the experiment's records, with its runs
        if keep_runs and copies and (results / record).is_file():
            atomic_write(out / "runs" / record, (results / record).read_bytes())
    if figures:
        report += _figure_lines("effects" in files, scalars or [])
    sections = [provenance_lines(runs, results)]
    if replays is not None:  # which CPU made each exploration phase, beside which made the runs
        section, replay_notes = replay_lines(runs, results, replays)
        sections.append(section)
        notes += replay_notes
    for section in sections:
        report += section.lines
    drawn = [*(["effects.png"] if not gain.empty else []), "figure2.png", "figure3.png"]
    files["results"] = out / "results.md"  # the generated part of the experiment's page
    atomic_write(files["results"], "\n".join(results_lines(
        rule, looks, every, per_run, runs, md, [ln for ln in gain_lines if ln.startswith("- ")],
        [ln for section in sections for ln in section.findings], drawn, [p.stem for p in pages],
    )))  # fmt: skip
    files["sittings"] = out / "sittings.md"
    atomic_write(files["sittings"], "\n".join(sitting_lines(runs, results)))
    report += ["The sitting log, which machine ran what and when: [sittings.md](sittings.md).", ""]
    if notes:
        heading = "## Notes on the runs (those left out, and defaults read)"
        report += [heading, "", *[f"- {n}" for n in notes], ""]
    atomic_write(files["report"], "\n".join(report))
    return Report(files, notes)


def _head_lines(title, runs, md, compare_paper, summary, rule, gain_lines) -> list[str]:
    """The report's opening: what its metrics are, how the +safety runs shaped their reward,
    Table 1, and the exploration-length comparison (secondary where a rule decides)."""
    return [
        f"# safex report: {title}",
        "",
        "Metrics (docs/design.md): Acc Reward = highest task-phase episode return; Exp. Length ="
        " mean exploration-phase episode length; Task Length = mean task-phase episode "
        "length; mean ± standard deviation over seeds.",
        "",
        *shaping_lines(runs),
        "## Table 1",
        "",
        md,
        *([IDP_NOTE, ""] if compare_paper and "idp" in set(summary.task) else []),
        *(
            ["## Does the safety model lengthen exploration?", ""]
            if rule is None
            else [FIXED_SAMPLE_HEADING, "", FIXED_SAMPLE_NOTE, ""]
        ),
        *gain_lines,
        "",
    ]


def _figure_lines(effects: bool, scalars: list[str]) -> list[str]:
    return [
        "## Figures",
        "",
        *(
            ["![The change in exploration length, per algorithm and task](effects.png)", ""]
            if effects
            else []
        ),
        "![Figure 2](figure2.png)",
        "",
        "![Figure 3](figure3.png)",
        "",
        *[f"![{tag}](scalar-{tag.replace('/', '-')}.png)\n" for tag in scalars],
    ]


def _missing_notes(per_run: pd.DataFrame, summary: pd.DataFrame, rule) -> list[str]:
    """A note for each run waiting for its twin, and each row (of the rule's cells, in an
    experiment in rounds) with no finished run."""
    notes = []
    for r in per_run[waiting_runs(per_run)].itertuples():
        twin = algorithms.label(r.algo, not r.safety)
        notes.append(
            f"{r.task}: {algorithms.label(r.algo, r.safety)} seed {r.seed} waits for its {twin} "
            "twin to finish: the comparison pairs the seeds that have both arms (Table 1 counts "
            "every finished run)"
        )
    for task in _tasks(summary):
        for algo, safety, label in rows(summary.algo):
            if rule is not None and f"{algo}/{task}" not in rule.cells:
                continue
            if summary[
                (summary.task == task) & (summary.algo == algo) & (summary.safety == safety)
            ].empty:
                notes.append(f"{task}: no finished run of {label}")
    return notes


def _write_tables(
    out: Path, md: str, summary: pd.DataFrame, per_run: pd.DataFrame, gain: pd.DataFrame
) -> dict[str, Path]:
    """Table 1 (Markdown, LaTeX, CSV), the per-run and the exploration tables; their paths by
    name, with the report's own."""
    files = {
        "table_md": out / "table1.md",
        "table_tex": out / "table1.tex",
        "table_csv": out / "table1.csv",
        "runs_csv": out / "runs.csv",
        "stats_csv": out / "exploration_stats.csv",
        "report": out / "report.md",
    }
    atomic_write(files["table_md"], md)
    atomic_write(files["table_tex"], table_latex(summary))
    atomic_write(files["table_csv"], summary.to_csv(index=False, float_format=FLOAT))
    atomic_write(files["runs_csv"], per_run.to_csv(index=False, float_format=FLOAT))
    atomic_write(files["stats_csv"], gain.to_csv(index=False, float_format=FLOAT))
    return files


def _draw(out: Path, runs: list[Run], gain, every: dict, scalar_data: dict, window: int) -> dict:
    """The figures: the change in exploration length (with the rule's decisions), Figures 2
    and 3, and one per training scalar asked for; their paths by name."""
    files = {}
    decided = {cell: (look.decision, look.change_pct) for cell, look in every.items() if look}
    if not gain.empty:  # a comparison to draw: both arms of some task
        files["effects"] = effects_figure(gain, decided, out / "effects")[0]
    for stem, column, label, title in (
        ("figure2", "return", "accumulated reward", "Figure 2: accumulated reward per episode"),
        ("figure3", "length", "episode length", "Figure 3: episode length per episode"),
    ):
        files[stem] = figure(runs, column, label, title, out / stem, window)[0]
    for tag, data in scalar_data.items():
        stem = "scalar-" + tag.replace("/", "-")
        files[stem] = scalar_figure(data, tag, out / stem)[0]
    return files


def _run_copies(results: Path, runs: list[Run], dest: Path, source_name: str) -> dict:
    """Where ``keep_runs`` copies each run: the same layout under ``dest``. Refused, before
    anything is written, where ``dest`` lies inside ``results`` (the copies would be read as
    more runs) or already holds a run that is not among these (it would join their tables)."""
    if dest.resolve() == results.resolve():
        return {}  # regenerating a published folder from its own runs
    if dest.resolve().is_relative_to(results.resolve()):
        raise SafexError(
            f"--keep-runs copies the runs to {dest}, inside {source_name}, where a later "
            "report would read them as more runs: choose an --out outside it."
        )
    copies = {r.path: dest / r.path.relative_to(results) for r in runs}
    kept = {c.resolve() for c in copies.values()}
    strays = sorted(
        str(c.parent) for c in dest.rglob("config.json") if c.parent.resolve() not in kept
    )
    if strays:
        raise SafexError(
            f"{dest} already holds {len(strays)} run(s) that are not finished runs of "
            f"{source_name} ({strays[0]}{', ...' if len(strays) > 1 else ''}): remove them or "
            "choose another --out, so the copies are exactly the runs of this report."
        )
    return copies


def _report_from_storage(
    uri, out, compare_paper, window, scalars, keep_runs, figures, models, replays
) -> Report:
    import tempfile

    from safex_cli.storage import Storage

    store = Storage(uri)
    with tempfile.TemporaryDirectory() as tmp:
        if store.pull_logs(Path(tmp)) == 0:
            raise SafexError(f"{uri} holds no run (config.json, episodes.csv, done).")
        return make_report(
            Path(tmp), Path(out or "report"), compare_paper, window, scalars, uri, keep_runs,
            figures, models, replays,
        )  # fmt: skip


def make_comparison(
    baseline: str,
    arms: list[str],
    out: Path,
    scalars: list[str] | None = None,
    figures: bool = True,
    rule: tuple[tuple[int, ...], float, float] | None = None,
) -> Path:
    """``safex compare``: several arms against one baseline (``comparison.md`` and ``.csv`` in
    ``out``). Each argument is a folder of finished runs of one task, an arm optionally named
    ``NAME=FOLDER``; the statistics are ``stats.compare_arms``'s. Each training scalar in
    ``scalars`` gets one figure with every arm that logged it (``comparison-<tag>.png``), unless
    not ``figures``. With ``rule`` (looks, margin in %, level), each arm is also decided by the
    stopping rule, the arms its family."""
    arm_runs: dict[str, list[Run]] = {}
    base_name, base = _load_arm(baseline, arm_runs)
    arm_tables = dict(_load_arm(a, arm_runs) for a in arms)
    tasks = {t for table in (base, *arm_tables.values()) for t in table.task}
    if len(tasks) > 1:
        raise SafexError(f"The arms are runs of different tasks ({', '.join(sorted(tasks))}).")
    result = compare_arms(base, arm_tables)
    lines = _comparison_head(base_name, len(arms), tasks.pop(), result)
    if rule is not None:
        lines += arm_decisions(base, arm_tables, StoppingRule(tuple(rule[0]), tuple(arm_tables),
                                                              rule[1], rule[2]))  # fmt: skip
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for tag in scalars or []:
        lines += _scalar_section(tag, arm_runs, result, out, figures)
    atomic_write(out / "comparison.csv", result.to_csv(index=False, float_format=FLOAT))
    atomic_write(out / "comparison.md", "\n".join(lines) + "\n")
    return out / "comparison.md"


def _load_arm(spec: str, arm_runs: dict[str, list[Run]]) -> tuple[str, pd.DataFrame]:
    """An arm of ``safex compare`` (``[NAME=]FOLDER``), checked: its name and per-run table; its
    runs go into ``arm_runs``."""
    name, _, folder = spec.rpartition("=") if "=" in spec else ("", "", spec)
    runs, _ = find_runs(Path(folder))
    arm_runs[name or folder] = runs
    if not runs:
        raise SafexError(
            f"{folder} holds no finished run (config.json, episodes.csv, and done or explored)."
        )
    table = per_run_table(runs)
    tasks = sorted(table.task.unique())
    if len(tasks) > 1:
        raise SafexError(f"{folder} holds runs of {', '.join(tasks)}: an arm is one task.")
    if len(table) < SPREAD_SEEDS:
        raise SafexError(f"{folder} holds one run: an arm needs at least {SPREAD_SEEDS} seeds.")
    if table.seed.duplicated().any():
        raise SafexError(f"{folder} holds two runs of one seed: an arm is one kind of run.")
    return name or folder, table


def _comparison_head(base_name: str, n_arms: int, task: str, result: pd.DataFrame) -> list[str]:
    """The comparison's title, its test in words, and its table of changes."""
    paired_design = bool((result.method != "dunnett").all())
    welch = ", or Welch's t test for an arm whose every seed is in one ratio with the baseline's"
    how = (
        "paired t tests of the per-seed log ratio (the arms share their random numbers with the "
        f"baseline){welch if (result.method == 'welch').any() else ''}, p-values adjusted by "
        "Holm's method, intervals at the Bonferroni level"
        if paired_design
        else "Dunnett's many-to-one test on log exploration lengths: adjusted p-values "
        "(scipy.stats.dunnett) and simultaneous 95% intervals"
    )
    lines = [
        f"# Exploration length: {n_arms} arm{'s' if n_arms > 1 else ''} against {base_name}",
        "",
        f"Task {task}; {how}. A change is claimed only where its adjusted p < 0.05.",
        "",
        "| arm | seeds | Exp. Length, baseline -> arm | change | 95% simultaneous | adjusted p |",
        "|---|---|---|---|---|---|",
    ]
    for _, r in result.iterrows():
        mark = "**" if r.p_adjusted < 0.05 else ""
        lines.append(
            f"| {r.arm} | {r.seeds} | {r.exp_length_baseline:.1f} -> {r.exp_length_arm:.1f} "
            f"| {mark}{r.change_pct:+.1f}%{mark} | [{r.low:+.1f}%, {r.high:+.1f}%] "
            f"| {r.p_adjusted:.3f} |"
        )
    return lines


def _scalar_section(
    tag: str, arm_runs: dict[str, list[Run]], result: pd.DataFrame, out: Path, figures: bool
) -> list[str]:
    """A training scalar over the exploration phase, per arm (its columns added to ``result``),
    and its figure."""
    means = {name: exploration_means(runs, tag) for name, runs in arm_runs.items()}
    result[f"{tag} explore_mean"] = [np.mean(means[a]) if means[a] else np.nan
                                     for a in result.arm]  # fmt: skip
    result[f"{tag} explore_min"] = [min(means[a], default=np.nan) for a in result.arm]
    result[f"{tag} explore_max"] = [max(means[a], default=np.nan) for a in result.arm]
    lines = [
        "",
        f"{tag} over the exploration phase (the mean of each run's rows up to its last "
        "exploration step): mean over seeds (smallest and largest seed's).",
        "",
        "| arm | seeds | mean (range) |",
        "|---|---|---|",
        *[
            f"| {name} | {len(v)} | {np.mean(v):.3f} ({min(v):.3f} to {max(v):.3f}) |"
            for name, v in means.items()
            if v
        ],
    ]
    curves = {
        name: curve
        for name, runs in arm_runs.items()
        for by_task in scalar_curves(runs, tag).values()
        for curve in by_task.values()
    }
    if not curves:
        raise SafexError(f"No arm's runs have the training scalar '{tag}' in scalars.csv.")
    late = ", ".join(n for n in arm_runs if n in curves and not means[n])
    if late:  # logged, but the first row came after the exploration phase had ended
        lines.append(
            f"\n({late}: no row of {tag} within the exploration phase; scalars.csv is "
            "written every log_every steps, and the phase ended sooner.)"
        )
    stem = "comparison-" + tag.replace("/", "-")
    if figures:
        arms_figure(curves, tag, out / stem)
        lines += ["", f"![{tag} of each arm]({stem}.png)"]
    if len(curves) < len(arm_runs):
        missing = ", ".join(n for n in arm_runs if n not in curves)
        lines.append(f"\n({missing}: no {tag} in their scalars.csv.)")
    return lines


def arm_decisions(
    base: pd.DataFrame, arms: dict[str, pd.DataFrame], rule: StoppingRule
) -> list[str]:
    """``safex compare --looks``: each arm against the baseline decided by the stopping rule,
    the arms its family; the paper's change is the baseline's algorithm's on its task where the
    arm's runs are its +safety variant."""
    algo, task = base.algo.iloc[0], base.task.iloc[0]
    plain = dict(zip(base.seed.astype(int), base.exp_length.astype(float), strict=True))
    lines = [
        "",
        f"## Decisions by the stopping rule (looks {', '.join(map(str, rule.looks))}; the "
        f"{len(rule.cells)} arms the family, each at {100 * rule.cell_alpha:.3g}%; margin "
        f"+-{rule.margin_pct:g}%)",
        "",
        "| arm | seeds | decision | change [sequential interval] | inside +- | paper | paper's"
        " change excluded | design |",
        "|---|---|---|---|---|---|---|---|",
    ]
    paper = paper_change(algo, task)
    if margin_holds_paper(rule.margin_pct, paper) and not base.safety.any():
        lines[1:1] = [
            "",
            f"The margin +-{rule.margin_pct:g}% holds the paper's {paper:+.1f}% on {task}: an arm "
            "found equivalent within it is not shown to differ from the paper's change either "
            "(docs/statistics.md).",
        ]
    for name, table in arms.items():
        safe = dict(zip(table.seed.astype(int), table.exp_length.astype(float), strict=True))
        own = bool(table.safety.all()) and set(table.algo) == {algo} and not base.safety.any()
        look = look_at(rule, name, plain, safe, paper_change(algo, task) if own else None)
        if look is None:
            lines.append(f"| {name} | - | no complete look yet (seeds 0-{rule.looks[0] - 1}) "
                         "| | | | | |")  # fmt: skip
        else:
            lines.append(decision_row(name, str(look.n), look))
    return lines


def exploration_means(runs: list[Run], tag: str) -> list[float]:
    """Per run that logged ``tag``, its mean over the exploration phase: the rows of
    ``scalars.csv`` up to the step at which the last exploration episode ended, empty cells
    left out."""
    means = []
    for r in runs:
        table = r.scalars
        explore = r.log[r.log.phase == "explore"]
        if table is None or tag not in table or explore.empty:
            continue
        values = table[table.step <= explore.env_steps.iloc[-1]][tag].dropna()
        if len(values):
            means.append(float(values.mean()))
    return means


def arms_figure(curves: dict[str, tuple], tag: str, path: Path) -> list[Path]:
    """One training scalar of several arms (``{arm: scalar_curves' tuple}``) in one figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    for k, (name, (x, mean, lo, hi, n)) in enumerate(curves.items()):
        ax.plot(x, mean, color=f"C{k}", label=f"{name} (n={n})", lw=1.4)
        ax.fill_between(x, lo, hi, color=f"C{k}", alpha=0.12, lw=0)
    ax.set(xlabel="environment step", ylabel=tag, title=f"{tag}: mean over seeds per arm")
    ax.legend(fontsize=7)
    fig.suptitle("shaded: 95% bootstrap interval of the mean", fontsize=9)
    fig.tight_layout()
    return _save(fig, path)
