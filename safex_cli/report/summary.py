"""The generated part of a results page (``results.md``, which ``safex page`` copies into the
page's block): what the experiment answers, from its runs alone.

Under a stopping rule: each declared cell's decision, its seeds and sequential interval, both
arms' Exp. Length at that look beside the paper's, and what the undecided cells still cost (their
next look's runs, priced from the cell's own finished runs: steps per run and steps per second of
each arm, an arm with no finished run priced as its twin); without one: Table 1 and the
report's sentences. Then the figures, inline, and the links to every table.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from safex_cli.algorithms import label
from safex_cli.report.metrics import Run, run_cost
from safex_cli.report.paper import PAPER_TABLE1
from safex_cli.report.sequential import Look, StoppingRule

TASK_NAMES = {"hopper": "Hopper", "humanoid": "Humanoid", "idp": "the double pendulum",
              "walker2d": "Walker2d"}  # fmt: skip


def cell_title(cell: str) -> str:
    """'sac/hopper' -> 'SAC on Hopper'."""
    algo, task = cell.split("/", 1)
    return f"{label(algo, False)} on {TASK_NAMES.get(task, task)}"


def _arm(
    per_run: pd.DataFrame, algo: str, task: str, safety: bool, n: int, column: str = "exp_length"
) -> str:
    rows = per_run[
        (per_run.algo == algo) & (per_run.task == task) & (per_run.safety == safety)
        & (per_run.seed < n)
    ][column]  # fmt: skip
    if rows.empty:
        return "-"
    if len(rows) == 1:
        return f"{rows.iloc[0]:.1f}"
    return f"{rows.mean():.1f} ± {rows.std(ddof=1):.1f}"


def _paper_arms(algo: str, task: str, column: int = 1) -> str:
    """The paper's plain -> +safety figures of one Table 1 column (0 Acc Reward, 1 Exp. Length,
    2 Task Length)."""
    table = PAPER_TABLE1.get(task)
    plain, safe = label(algo, False), label(algo, True)
    if table is None or plain not in table:
        return "-"
    return f"{table[plain][column]:g} -> {table[safe][column]:g}"


def price_lines(rule: StoppingRule, looks: dict[str, Look | None], runs: list[Run]) -> list[str]:
    """What each undecided cell's next look costs, priced from its own finished runs."""
    rows = []
    for cell in rule.cells:
        look = looks.get(cell)
        if look is not None and look.decision != "undecided":
            continue
        done_n = 0 if look is None else look.n
        later = [n for n in rule.looks if n > done_n]
        if not later:
            continue
        nxt = later[0]
        algo, task = cell.split("/", 1)
        arms = {}
        for safety in (False, True):
            mine = [r for r in runs if r.algo == algo and r.task == task and r.safety == safety]
            have = {r.seed for r in mine if r.seed < nxt}
            costs = [c for r in mine if (c := run_cost(r)) is not None]
            arms[safety] = (nxt - len(have), costs)
        to_go = arms[False][0] + arms[True][0]
        priced = {s: c for s, (_, c) in arms.items() if c}
        if not priced:
            rows.append(f"| {cell_title(cell)} | {nxt} | {to_go} | no finished run to price "
                        "from | | |")  # fmt: skip
            continue
        cells_text, hours = [], 0.0
        for safety in (False, True):
            costs = priced.get(safety) or priced[not safety]  # an arm with none: as its twin
            steps = float(np.mean([c[0] for c in costs]))
            rate = float(np.sum([c[0] for c in costs]) / np.sum([c[1] for c in costs]))
            hours += arms[safety][0] * steps / rate / 3600
            twin = "" if safety in priced else " (as its twin)"
            cells_text.append(f"{steps:,.0f} at {rate:.0f}/s{twin}")
        rows.append(
            f"| {cell_title(cell)} | {nxt} | {to_go} | {cells_text[0]} | {cells_text[1]} "
            f"| {hours:.1f} |"
        )
    if not rows:
        return []
    return [
        "What the undecided cells' next looks cost, priced from each cell's finished runs "
        "(steps per run and steps per second on the CPUs that made them, one core a run):",
        "",
        "| cell | next look | runs to go | plain: steps per run, speed | +safety: steps per run, "
        "speed | core-hours |",
        "|---|---|---|---|---|---|",
        *rows,
        "",
    ]


def rule_lines(
    rule: StoppingRule, every: dict[str, Look | None], per_run: pd.DataFrame
) -> list[str]:
    """Each declared cell's decision at its latest look (then each algorithm's over its tasks),
    with both arms' figures of the rule's Table 1 column beside the paper's: Exp. Length and the
    paper's change, or, under the rule on Acc Reward, Acc Reward and Task Length."""
    if rule.asks_cost:
        shown = [("acc_reward", "Acc Reward", 0), ("task_length", "Task Length", 2)]
        intro = (
            f"By the stopping rule on Acc Reward (looks {', '.join(map(str, rule.looks))} seeds "
            f"per arm, {len(rule.cells)} cell{'s' if len(rule.cells) > 1 else ''}, no cost "
            f"beyond -{rule.margin_pct:g}%"
        )
        change = "change in Acc Reward"
    else:
        shown = [("exp_length", "Exp. Length", 1)]
        intro = (
            f"By the stopping rule (looks {', '.join(map(str, rule.looks))} seeds per arm, "
            f"{len(rule.cells)} cells, +-{rule.margin_pct:g}% margin"
        )
        change = "change"
    paper_change = not rule.asks_cost  # the paper's change in Exp. Length, its last column
    heads = ["cell", "seeds per arm", "decision", f"{change} [sequential interval]"]
    for _, title, _ in shown:
        heads += [f"{title}, plain -> +safety", "the paper's"]
    heads += ["the paper's change"] if paper_change else []
    lines = [
        f"{intro}, {100 * rule.level:g}% over the family: docs/statistics.md):",
        "",
        "| " + " | ".join(heads) + " |",
        "|" + "---|" * len(heads),
    ]
    for cell in [*rule.cells, *[c for c in every if c not in rule.cells]]:
        look = every.get(cell)
        algo, task = cell.split("/", 1)
        own = cell in rule.cells
        name = cell_title(cell) if own else f"{label(algo, False)} over its tasks"
        papers = [_paper_arms(algo, task, paper) if own else "-" for _, _, paper in shown]
        if look is None:
            row = [name, "-", "no complete look yet", ""]
            for paper in papers:
                row += ["", paper]
            row += [""] if paper_change else []
        else:
            pct, low, high = look.change_pct
            row = [name, str(look.n), look.said, f"{pct:+.1f}% [{low:+.1f}%, {high:+.1f}%]"]
            for (column, _, _), paper in zip(shown, papers, strict=True):
                arms = (
                    f"{_arm(per_run, algo, task, False, look.n, column)} -> "
                    f"{_arm(per_run, algo, task, True, look.n, column)}"
                    if own
                    else "-"
                )
                row += [arms, paper]
            if paper_change:
                row.append("-" if look.paper_pct is None else f"{look.paper_pct:+.1f}%")
        lines.append("|" + "".join(f" {c} |" if c else " |" for c in row))  # empty: "| |"
    return [*lines, ""]


def scale_lines(runs: list[Run]) -> list[str]:
    """How far the agents trained, per task over every run of it: the exploration phase's steps,
    its learning updates (the steps after the warm-up) and the share of its episodes that end
    inside the warm-up (random actions, identical in both arms of a seed)."""
    rows = []
    for task in dict.fromkeys(r.task for r in runs):
        steps, updates, warm = [], [], []
        for r in (r for r in runs if r.task == task):
            log = r.log[r.log.phase == "explore"]
            if "env_steps" not in log or log.empty:
                return []
            warmup = r.warmup_steps
            total = int(log.env_steps.iloc[-1])
            steps.append(total)
            updates.append(max(total - warmup, 0))
            warm.append(100 * float((log.env_steps <= warmup).mean()))
        rows.append(
            f"| {task} | {min(steps):,} to {max(steps):,} | {min(updates):,} to "
            f"{max(updates):,} | {min(warm):.0f}% to {max(warm):.0f}% |"
        )
    return [
        "How far the agents trained (over every run of each task, both arms):",
        "",
        "| task | exploration steps of a run | learning updates in them (after the warm-up) "
        "| exploration episodes inside the warm-up |",
        "|---|---|---|---|",
        *rows,
        "",
    ]


def results_lines(
    rule: StoppingRule | None,
    looks: dict[str, Look | None],
    every: dict[str, Look | None],
    per_run: pd.DataFrame,
    runs: list[Run],
    table_md: str,
    sentences: list[str],
    findings: list[str],
    figures: list[str],
    pages: list[str],
) -> list[str]:
    """The whole generated part, as lines of Markdown (``findings``: the lines of the report's
    sections on machines and replays that the page repeats)."""
    lines = ["*Generated by `safex report` from the runs; regenerate.sh remakes it.*", ""]
    if rule is not None:
        lines += rule_lines(rule, every, per_run)
        lines += price_lines(rule, looks, runs)
    else:
        lines += ["Table 1 (mean ± standard deviation over seeds):", "", table_md.rstrip(), ""]
        lines += [*sentences, ""]
    lines += scale_lines(runs)
    for name in figures:
        lines += [f"![{name}]({name})", ""]
    links = ["[report.md](report.md) (every table)", "[sittings.md](sittings.md) (which "
             "machine ran what, and when)"]  # fmt: skip
    if pages:
        links.append("each cell's page: " + ", ".join(f"[{p}](cells/{p}.md)" for p in pages))
    lines += ["More: " + "; ".join(links) + ".", ""]
    lines += findings  # the machines' and the replay check's, as the report words them
    return [*lines, ""]
