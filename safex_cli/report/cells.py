"""One page per declared cell of an experiment run in rounds (``cells/<algo>-<task>.md``): the
rule's decision, the arms' exploration lengths beside the paper's, how the gap moves as the
agents learn, the warm-up's share, and what the shaping did, from the cell's runs alone."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from safex_cli.files import atomic_write
from safex_cli.report.metrics import Run, run_cost
from safex_cli.report.paper import PAPER_TABLE1
from safex_cli.report.sequential import Look, StoppingRule

BLOCKS = 10  # the exploration phase in tenths: 250 episodes each at the paper's 2500
SCALARS = ("safety/rank_corr", "safety/pred_max", "losses/critic")


def explore_log(run: Run) -> pd.DataFrame:
    return run.log[run.log.phase == "explore"].reset_index(drop=True)


def in_warmup(run: Run) -> pd.Series:
    """Which exploration episodes end inside the warm-up (random actions, no update yet)."""
    log = explore_log(run)
    return log.env_steps <= run.warmup_steps


def blocks(run: Run, label_max: float | None = None) -> pd.DataFrame:
    """Per tenth of the exploration phase: mean episode length, and over the scalar windows
    logged in it, the mean rank correlation, the largest prediction, the largest reward factor
    ``1 + alpha * prediction`` (alpha as its episodes logged it), the mean critic loss and, given
    the model's largest training label, the share of windows whose largest prediction is above
    it (states the model extrapolates to)."""
    log = explore_log(run)
    size = max(1, math.ceil(run.episodes_per_phase / BLOCKS))
    log = log.assign(block=log.episode // size)
    out = log.groupby("block").agg(
        length=("length", "mean"), last_step=("env_steps", "max"), alpha=("alpha", "mean")
    )
    scalars = run.scalars if run.scalars is not None else pd.DataFrame({"step": []})
    scalars = scalars[scalars.step <= log.env_steps.iloc[-1]].sort_values("step")
    if scalars.empty:
        return out
    # each window read with the episode it ended in: its block and its shaping alpha
    ends = log[["env_steps", "block", "alpha"]].sort_values("env_steps")
    windows = pd.merge_asof(
        scalars, ends, left_on="step", right_on="env_steps", direction="forward"
    )
    if "safety/pred_max" in windows:
        windows["factor"] = 1 + windows.alpha * windows["safety/pred_max"]
        if label_max is not None:
            logged = windows["safety/pred_max"].notna()
            windows["above"] = (windows["safety/pred_max"] > label_max).where(logged)
    named = {"safety/rank_corr": "rank_corr", "safety/pred_max": "pred_max",
             "factor": "factor", "losses/critic": "critic", "above": "above"}  # fmt: skip
    how = {"rank_corr": "mean", "pred_max": "max", "factor": "max", "critic": "mean",
           "above": "mean"}  # fmt: skip
    present = {tag: name for tag, name in named.items() if tag in windows}
    per_block = (
        windows.rename(columns=present)
        .groupby("block")
        .agg({name: how[name] for name in present.values()})
    )
    return out.join(per_block)


def _capped_share(run: Run) -> float:
    """The share of a run's exploration steps in episodes that reach its step cap."""
    log = explore_log(run)
    return float(log.length[log.length >= run.cap].sum() / log.length.sum())


def _cost_lines(plain: list[Run], safe: list[Run]) -> list[str]:
    """Each arm's speed (steps per second of its own clock) and the core-hours of a seed's
    pair, on the CPUs that made them."""
    speeds, hours = [], []
    for arm in (plain, safe):
        costs = [run_cost(r) for r in arm]
        if None in costs:
            return []
        speeds.append(np.mean([steps / seconds for steps, seconds in costs]))
        hours.append([seconds / 3600 for _, seconds in costs])
    pairs = np.array(hours[0]) + np.array(hours[1])
    cpus = sorted({str(seg.get("cpu")) for r in plain + safe for seg in r.provenance or []})
    return [
        f"Cost: {speeds[0]:.0f} steps per second in the plain arm and {speeds[1]:.0f} in the "
        f"+safety arm (each run on one core, by its own clock), {pairs.mean():.2f} core-hours "
        f"a seed's pair ({pairs.min():.2f} to {pairs.max():.2f}), on "
        f"{'; '.join(cpus) if cpus else 'CPUs not recorded'}."
    ]


def _mean_over(tables: list[pd.DataFrame], column: str) -> pd.Series:
    present = [t[column] for t in tables if column in t]
    return pd.concat(present, axis=1).mean(axis=1) if present else pd.Series(dtype=float)


def _fmt(v: float, spec: str = ".1f") -> str:
    return "" if v is None or not np.isfinite(v) else format(v, spec)


def _pct(v: float) -> str:
    return f"{100 * math.expm1(v):+.1f}%"


def cell_page(
    algo: str, task: str, plain: list[Run], safe: list[Run], look: Look | None, rule: StoppingRule,
    label_max: float | None = None,
) -> str:  # fmt: skip
    """The page of one cell, from its runs by seed (both arms) and its latest look; given its
    model's largest training label, how often the shaping used predictions above it."""
    from safex_cli.algorithms import REGISTRY
    from safex_cli.tasks import TASKS

    label = REGISTRY[algo].label
    title = f"{label} on {TASKS[task].env_id if task in TASKS else task}"
    n = look.n if look is not None else min(len(plain), len(safe))
    by_seed = [{r.seed: r for r in arm} for arm in (plain, safe)]
    seeds = [s for s in range(n) if s in by_seed[0] and s in by_seed[1]]
    plain = [by_seed[0][s] for s in seeds]
    safe = [by_seed[1][s] for s in seeds]
    lines = [f"# {title} (`{algo}/{task}`)", "", *_look_lines(look, rule)]
    if not seeds:
        return "\n".join(lines)
    lengths = [[explore_log(r).length.mean() for r in arm] for arm in (plain, safe)]
    lines += _length_tables(label, task, seeds, lengths)
    lines += _phase_lines(plain, safe, lengths)
    over = f"seed {seeds[0]}" if len(seeds) == 1 else f"mean over seeds {seeds[0]}-{seeds[-1]}"
    lines += ["", f"## As the agents learn ({over}, per tenth of the exploration phase)", ""]
    lines += _learning_lines(label, plain, safe, label_max)
    return "\n".join(lines)


def _look_lines(look: Look | None, rule: StoppingRule) -> list[str]:
    """What the cell's latest look said, or that it has none yet."""
    if look is None:
        return ["No complete look yet: the rule's first look needs seeds "
                f"0-{rule.looks[0] - 1} of both arms.", ""]  # fmt: skip
    paper = "" if look.paper_pct is None else f"; the paper's change {look.paper_pct:+.1f}%"
    low, high = _pct(look.low), _pct(look.high)
    metric = "the change in Acc Reward " if rule.asks_cost else ""
    return [
        f"**{look.said}** at the look of {look.n} seeds per arm: {metric}"
        f"{_pct(look.estimate)} [{low}, {high}] ({look.design}, the rule's sequential "
        f"interval{paper}; inside +-{look.smallest_margin_pct:.1f}%)."
        + (f" {look.note[:1].upper()}{look.note[1:]}." if look.note else ""),
        "",
    ]


def _length_tables(label: str, task: str, seeds: list[int], lengths: list[list[float]]) -> list:
    """Exp. Length by arm (beside the paper's), then by seed with each seed's change."""
    # one seed has no spread to print: its length stands alone
    shown = [f"{np.mean(v):.1f}" + (f" +- {np.std(v, ddof=1):.1f}" if len(v) > 1 else " (one seed)")
             for v in lengths]  # fmt: skip
    row = PAPER_TABLE1.get(task, {})
    paper_plain, paper_safe = (row.get(key, (None, None))[1] for key in (label, f"{label}+Ours"))
    return [
        "| arm | Exp. Length, mean +- sd over seeds | the paper's |",
        "|---|---|---|",
        f"| {label} | {shown[0]} | {_fmt(paper_plain, 'g')} |",
        f"| {label}+safety | {shown[1]} | {_fmt(paper_safe, 'g')} |",
        "",
        "| seed | " + " | ".join(map(str, seeds)) + " |",
        "|---|" + "---|" * len(seeds),
        f"| {label} | " + " | ".join(f"{v:.1f}" for v in lengths[0]) + " |",
        f"| {label}+safety | " + " | ".join(f"{v:.1f}" for v in lengths[1]) + " |",
        "| change | " + " | ".join(
            _pct(math.log(b / a)) if a > 0 and b > 0 else "" for a, b in zip(*lengths, strict=True)
        ) + " |",
        "",
    ]  # fmt: skip


def _phase_lines(plain: list[Run], safe: list[Run], lengths: list[list[float]]) -> list[str]:
    """Where the phase's steps went: the warm-up, the step cap, the runs' cost, and the change
    without the warm-up's episodes."""
    lines = []
    warm = [[in_warmup(r) for r in arm] for arm in (plain, safe)]
    share = np.mean([w.mean() for w in warm[0]])
    same = all(a.equals(b) for a, b in zip(*warm, strict=True))
    lines.append(
        f"Warm-up: {100 * share:.1f}% of the exploration episodes end inside the first "
        f"{plain[0].warmup_steps:,} steps ("
        + ("identical in both arms on every seed" if same else "not identical in both arms")
        + ")."
    )
    capped = [np.mean([_capped_share(r) for r in arm]) for arm in (plain, safe)]
    cap = plain[0].cap
    lines.append(
        f"At the cap: {100 * capped[0]:.1f}% of the plain arm's exploration steps and "
        f"{100 * capped[1]:.1f}% of the +safety arm's are in episodes that reach the step cap of "
        f"{cap}, where an episode cannot grow longer; the cap bounds any change of the mean at "
        f"{_pct(math.log(cap / np.mean(lengths[0])))} over the plain arm's "
        f"{np.mean(lengths[0]):.1f}."
    )
    lines += _cost_lines(plain, safe)
    after = [[explore_log(r)[~w].length.mean() for r, w in zip(arm, ws, strict=True)]
             for arm, ws in zip((plain, safe), warm, strict=True)]  # fmt: skip
    ratios = np.log(np.array(after[1]) / np.array(after[0]))
    if len(ratios) > 1 and np.isfinite(ratios).all():
        half = stats.t.ppf(0.975, len(ratios) - 1) * ratios.std(ddof=1) / math.sqrt(len(ratios))
        lines.append(
            f"Without them (a secondary analysis: a fixed-sample paired 95% interval, not the "
            f"rule's): {_pct(ratios.mean())} [{_pct(ratios.mean() - half)}, "
            f"{_pct(ratios.mean() + half)}]."
        )
    return lines


def _learning_lines(
    label: str, plain: list[Run], safe: list[Run], label_max: float | None
) -> list[str]:
    """The phase by tenths: both arms' lengths, the shaping's weight, the model's ranking and
    largest predictions (and how often they pass the labels' largest), the critics' losses."""
    # each run's logs read once, every column taken from its one table
    plain_blocks = [blocks(r) for r in plain]
    safe_blocks = [blocks(r, label_max) for r in safe]
    table = pd.DataFrame(
        {
            "plain": _mean_over(plain_blocks, "length"),
            "safe": _mean_over(safe_blocks, "length"),
            "rank_corr": _mean_over(safe_blocks, "rank_corr"),
            "pred_max": _mean_over(safe_blocks, "pred_max"),
            "factor": _mean_over(safe_blocks, "factor"),
            "critic_plain": _mean_over(plain_blocks, "critic"),
            "critic_safe": _mean_over(safe_blocks, "critic"),
            "alpha": _mean_over(safe_blocks, "alpha"),
            "above": _mean_over(safe_blocks, "above"),
        }
    )
    above = label_max is not None and table.above.notna().any()
    size = max(1, math.ceil(plain[0].episodes_per_phase / BLOCKS))
    lines = [
        f"| episodes | {label} length | +safety length | change | alpha | rank corr | largest "
        "prediction | " + ("windows above the labels' largest | " if above else "")
        + "largest reward factor | critic loss, plain | critic loss, +safety |",
        "|---|---|---|---|---|---|---|---|---|---|" + ("---|" if above else ""),
    ]
    for block, r in table.iterrows():
        first, last = int(block) * size, int(block) * size + size - 1
        change = _pct(math.log(r.safe / r.plain)) if r.plain > 0 and r.safe > 0 else ""
        lines.append(
            f"| {first}-{last} | {_fmt(r.plain)} | {_fmt(r.safe)} | {change} | "
            f"{_fmt(r.alpha, '.2f')} | "
            f"{_fmt(r.rank_corr, '.2f')} | {_fmt(r.pred_max, '.3f')} | "
            + (f"{_fmt(100 * r.above, '.0f')}{'%' if np.isfinite(r.above) else ''} | "
               if above else "")
            + f"{_fmt(r.factor, '.3f')} | "
            f"{_fmt(r.critic_plain, '.3g')} | {_fmt(r.critic_safe, '.3g')} |"
        )
    lines += ["", _gap_line(table, size)]
    lines += [
        "",
        "Alpha: the shaping's weight, the mean over the block's +safety episodes (it falls to "
        "0 over the phase). Rank corr: the safety model's rank correlation with the true steps "
        "to the end on the agent's own states (mean over the logged windows); largest "
        "prediction and reward factor `1 + alpha * prediction`: each seed's largest over the "
        "block's windows, averaged over the seeds; critic loss: the mean over the windows."
        + (f" Windows above the labels' largest: the share of the block's logged windows (over "
           f"the seeds) whose largest prediction exceeds {label_max:.3f}, the largest label the "
           "model was pretrained on: states it extrapolates to." if above else ""),
        "",
    ]
    return lines


GAP_PCT = 10.0  # a tenth's change beyond this is "the arms apart" (the rule's margin)


def _gap_line(table: pd.DataFrame, size: int) -> str:
    """When in the phase the arms' mean lengths are more than GAP_PCT apart, beside alpha."""
    ratio = np.log(table.safe / table.plain)
    apart = table.index[np.abs(ratio) > math.log1p(GAP_PCT / 100)]
    if len(apart) == 0:
        return (f"The gap: no tenth of the phase has the arms' mean lengths more than "
                f"{GAP_PCT:g}% apart.")  # fmt: skip
    first, last = int(apart.min()), int(apart.max())
    alphas = table.alpha.loc[[first, last]]
    return (
        f"The gap: the arms' mean lengths are more than {GAP_PCT:g}% apart in {len(apart)} of "
        f"the {len(table)} tenths, from episodes {first * size}-{first * size + size - 1} "
        f"(alpha {_fmt(alphas.iloc[0], '.2f')}) to {last * size}-{last * size + size - 1} "
        f"(alpha {_fmt(alphas.iloc[1], '.2f')})."
    )


def model_label_max(path: Path) -> float | None:
    """The largest training label a pretrained model saved (``label_range``), None where there
    is no such model; a file that is not one is refused in one sentence (``load_safety_model``)."""
    if not path.is_file():
        return None
    from safex_cli.safety.model import load_safety_model

    _, saved = load_safety_model(path)
    return float(saved["label_range"][1])


def write_cell_pages(
    runs: list[Run], rule: StoppingRule, looks: dict[str, Look | None], out: Path,
    models: Path | None = None,
) -> list[Path]:  # fmt: skip
    """``out/cells/<algo>-<task>.md`` for every declared cell; returns the pages written. With
    ``models`` (pretrain's layout, ``<task>/safety.pt``), each page gives how often the shaping
    used predictions above its model's largest training label."""
    written = []
    for cell in rule.cells:
        algo, task = cell.split("/", 1)
        arms = [
            sorted((r for r in runs if (r.algo, r.task, r.safety) == (algo, task, s)),
                   key=lambda r: r.seed)
            for s in (False, True)
        ]  # fmt: skip
        path = Path(out) / "cells" / f"{algo}-{task}.md"
        path.parent.mkdir(parents=True, exist_ok=True)
        label_max = model_label_max(Path(models) / task / "safety.pt") if models else None
        atomic_write(path, cell_page(algo, task, *arms, looks.get(cell), rule, label_max))
        written.append(path)
    return written
