"""The ``safex`` command line: parse, call one function, print. No logic lives here."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from safex_cli.errors import Interrupted, SafexError
from safex_cli.tasks import TASK_HELP

app = typer.Typer(
    help="Safe exploration using demonstrations: demos -> safety labels -> safety model -> "
    "training runs (SAC, Proto, L2E, each with and without the safety reward) -> Table 1 and "
    "Figures 2-3.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
    rich_markup_mode=None,  # click's help: it wraps the descriptions and never cuts a name
)
demos_app = typer.Typer(
    help="Inspect and check demonstration files.", no_args_is_help=True, rich_markup_mode=None
)
app.add_typer(demos_app, name="demos")
out = Console()


def _version(value: bool) -> None:
    if value:
        from importlib.metadata import version

        print(f"safex {version('safex')}")
        raise typer.Exit()


@app.callback()
def _options(
    version: bool = typer.Option(
        False,
        "--version",
        callback=_version,
        is_eager=True,
        help="Print safex's version (of the installed package) and exit.",
    ),
) -> None:
    """The options of safex itself (the app's help is its description)."""


FORCE = typer.Option(False, "--force", help="Replace an existing output.")
STORAGE = typer.Option(
    None,
    help="Keep the runs in this folder or pyarrow.fs URI (s3://bucket/prefix, gs://...), not "
    "in results/: a cluster with no shared disk. Each run works in a local folder, copies itself "
    "there after every checkpoint, and resumes from there on any node.",
)
WANDB = typer.Option(
    None,
    "--wandb",
    metavar="PROJECT",
    help="Mirror each run to Weights & Biases (the 'wandb' extra): its config, scalars and "
    "episode rows, one W&B run per run, named after its directory, grouped by experiment; "
    "resumed with it. WANDB_MODE=offline keeps them on this machine.",
)
SET = typer.Option(
    None,
    "--set",
    metavar="KEY=VALUE",
    help="Any setting, e.g. sac.lr=1e-3 or shaping.learn=false (repeatable; "
    "'safex settings' lists them with their defaults).",
)


def _algos() -> str:
    from safex_cli.algorithms import REGISTRY

    return ", ".join(REGISTRY)


def _profiles() -> str:
    from safex_cli.config import PROFILES

    return ", ".join(PROFILES)


def _default(key: str):
    from safex_cli.config import default_of

    return default_of(key)


def _dflt(key: str) -> str:
    """'(paper: N)', from the configuration itself (never a copy of it)."""
    from safex_cli.config import default_of

    return f"(paper: {default_of(key, 'paper')})"


TERMINAL_LABEL = typer.Option(
    "zero",
    "--terminal-label",
    help="The label of a terminated episode's final observation: zero, or formula (the "
    "formula at i = N, strongly negative: docs/design.md).",
)


@app.command("record-demos")
def record_demos_cmd(
    task: str = typer.Argument(..., help=TASK_HELP),
    episodes: int = typer.Option(100, "--episodes", "-n", min=1, help="Episodes to record."),
    policy: str = typer.Option(
        "random", help="random, sac (train a demonstrator first), or a run directory/checkpoint."
    ),
    demonstrator_steps: int = typer.Option(
        20_000, min=1, help="Environment steps to train the SAC demonstrator (with --policy sac)."
    ),
    seed: int = typer.Option(0, min=0, help="Seed of the environment and the policy."),
    out_file: Path = typer.Option(
        None, "--out", help="Output file (default: data/demos/<task>.h5)."
    ),
    force: bool = FORCE,
    terminal_label: str = TERMINAL_LABEL,
    termination: str = typer.Option(
        "failure",
        help="What the task's termination means: failure (a fall, as in Gymnasium's locomotion "
        "tasks; known for hopper, walker2d, humanoid, idp), or success (a goal reached, as in "
        "MountainCarContinuous-v0): refused, as the safety formula would call the goal the "
        "least safe state. Kept in the file.",
    ),
    env_kwarg: list[str] = typer.Option(
        None,
        "--env-kwarg",
        metavar="KEY=VALUE",
        help="A keyword argument of the environment (gym.make), a TOML literal, e.g. "
        "healthy_reward=0 (repeatable): kept in the file; a run uses these demonstrations only "
        "with the same --set env_kwargs.KEY=VALUE.",
    ),
    threads: int = typer.Option(
        _default("threads"),
        min=1,
        help="Torch threads of the demonstrator's training and the recording (as safex train's); "
        "they change the numbers, so a demonstrator is reused only with the same threads.",
    ),
    settings: list[str] = typer.Option(
        None,
        "--set",
        metavar="KEY=VALUE",
        help="A setting of the SAC demonstrator's run (with --policy sac), e.g. sac.lr=1e-3 "
        "(repeatable; 'safex settings' lists them): another demonstrator, trained anew.",
    ),
) -> None:
    """Record labelled demonstrations of a policy into an HDF5 file.

    With --policy sac a SAC demonstrator is trained first (in data/demonstrators/, reused by a
    recording with the same settings); Ctrl-C or SIGTERM while it trains stops with status 130
    and writes no file, and the same command resumes its training, then records."""
    from safex_cli.config import env_kwargs_of, parse_assignments
    from safex_cli.demonstrators import record_demos

    path = record_demos(
        task, episodes, policy, seed, out_file, force, demonstrator_steps,
        terminal_label=terminal_label, env_kwargs=env_kwargs_of(env_kwarg or [], "--env-kwarg"),
        threads=threads, settings=parse_assignments(settings or []), termination=termination,
    )  # fmt: skip
    out.print(f"wrote {path}")
    _assumption_notes(path)


@app.command("import-demos")
def import_demos_cmd(
    source: str = typer.Argument(
        ..., help="A Minari dataset id or folder, or a D4RL-layout HDF5 file."
    ),
    task: str = typer.Option(
        None, help="Task the demonstrations are for (default: the dataset's)."
    ),
    out_file: Path = typer.Option(
        None, "--out", help="Output file (default: data/demos/<task>.h5)."
    ),
    force: bool = FORCE,
) -> None:
    """Import demonstrations (Minari or D4RL) into a labelled safex demonstration file."""
    from safex_cli.demos.importers import import_demos

    out.print(f"wrote {import_demos(source, task, out_file, force)}")


@app.command("export-demos")
def export_demos_cmd(
    file: Path = typer.Argument(..., help="A safex demonstration file."),
    minari_id: str = typer.Option(..., help="Dataset id to create, e.g. safex/hopper/random-v0."),
    force: bool = FORCE,
) -> None:
    """Write a demonstration file as a Minari dataset under MINARI_DATASETS_PATH."""
    from safex_cli.demos.importers import export_demos

    out.print(f"wrote {export_demos(file, minari_id, force)}")


@app.command("label")
def label_cmd(
    file: Path = typer.Argument(..., help="A safex demonstration file."),
    c: float | None = typer.Option(
        None,
        "--c",
        help="Normalising constant C (default: the environment's episode cap, 500 for the "
        "paper's tasks).",
        show_default=False,
    ),
    eps: float = typer.Option(1e-10, "--eps", help="The small constant eps of the formula."),
    terminal_label: str = TERMINAL_LABEL,
) -> None:
    """(Re)compute the safety labels of every state: log(N+eps-i)/log(N+eps) * N/C."""
    from safex_cli.demos.store import label_file, summarize

    lo, hi = summarize(label_file(file, c, eps, terminal_label))["labels"]
    out.print(f"labelled {file}: safety in [{lo:.4f}, {hi:.4f}]")


@demos_app.command("list")
def demos_list_cmd(
    directory: Path = typer.Argument(Path("data/demos"), help="Folder to list."),
) -> None:
    """List the demonstration files of a folder."""
    from safex_cli.demos.store import read_attrs

    if not directory.is_dir():
        raise SafexError(f"{directory} is not a folder.")
    table = Table("file", "environment", "episodes", "steps", "source")
    for path in sorted(directory.glob("*.h5")):
        try:
            a = read_attrs(path)
            table.add_row(
                path.name,
                a["env_id"],
                str(a.get("total_episodes", "?")),
                str(a.get("total_steps", "?")),
                str(a.get("source", "?")),
            )
        except SafexError as e:
            table.add_row(path.name, "[red]unreadable", "", "", str(e))
    out.print(table)


@demos_app.command("show")
def demos_show_cmd(file: Path = typer.Argument(..., help="A safex demonstration file.")) -> None:
    """Summarise a demonstration file: environment, source, lengths, returns, labels."""
    from safex_cli.demos.store import assumption_notes, read_demos, summarize
    from safex_cli.progress import note

    s = summarize(read_demos(file, require_labels=False))
    table = Table(show_header=False, box=None)
    for key in ("file", "env_id", "source", "policy", "seed", "episodes", "steps"):
        table.add_row(key, escape(str(s[key])))
    for key in ("demonstrator", "demonstrator settings", "recorded", "made by"):
        if key in s:
            table.add_row(key, escape(s[key]))
    table.add_row("spaces", f"obs {s['obs_dim']}, action {s['act_dim']}")
    table.add_row("length", "min {} / mean {:.1f} / max {}".format(*s["length"]))
    table.add_row("return", "min {:.1f} / mean {:.1f} / max {:.1f}".format(*s["return"]))
    table.add_row("ends", f"{s['terminated']} terminated, {s['truncated']} truncated")
    table.add_row("termination", f"{s['termination']} (what a termination means)")
    table.add_row(
        "safety",
        "[{:.4f}, {:.4f}]".format(*s["labels"])
        + f"  (C={s['safety_c']}, eps={s['safety_eps']}, final state: {s['safety_terminal']})",
    )
    out.print(table)
    for text in assumption_notes(s):
        note(text)


def _assumption_notes(path: Path) -> None:
    """Say what of the paper's assumptions these demonstrations break (termination, sign)."""
    from safex_cli.demos.store import assumption_notes, read_demos, summarize
    from safex_cli.progress import note

    for text in assumption_notes(summarize(read_demos(path, require_labels=False))):
        note(text)


@demos_app.command("validate")
def demos_validate_cmd(
    file: Path = typer.Argument(..., help="A safex demonstration file."),
) -> None:
    """Check a demonstration file; exit 0 when valid, else print the first problem and exit 2."""
    from safex_cli.demos.store import read_demos

    d = read_demos(file)
    out.print(f"{file} is valid: {len(d.episodes)} episodes of {d.env_id}")


@app.command("train")
def train_cmd(
    algo: str = typer.Option("sac", help=f"{_algos()} (the registry, algorithms.py)."),
    task: str = typer.Option(..., help=TASK_HELP),
    seed: int = typer.Option(0, min=0, help="Seed of everything random in the run."),
    safety: bool = typer.Option(
        False,
        "--safety",
        help="Shape the reward with the safety model: r * (1 + alpha * safety), or r + alpha * "
        "safety * |r| with --set shaping.form=sign_aware (for negative rewards).",
    ),
    demos: str = typer.Option(
        None,
        help="With --safety: pretrain the safety model on this demonstration file first "
        "(reused when it was already pretrained with the same options).",
    ),
    safety_model: str = typer.Option(None, help="With --safety: a model from 'safex pretrain'."),
    profile: str = typer.Option(
        None, help=f"{_profiles()}: sets the budgets (default: paper; 'safex settings')."
    ),
    episodes_per_phase: int = typer.Option(
        None,
        min=1,
        help=f"Episodes of each phase (exploration, then task) {_dflt('episodes_per_phase')}.",
    ),
    warmup_steps: int = typer.Option(
        None, min=0, help=f"Uniform-random steps before learning {_dflt('warmup_steps')}."
    ),
    batch_size: int = typer.Option(None, min=1, help=f"Minibatch size {_dflt('batch_size')}."),
    buffer_size: int = typer.Option(
        None, min=1, help=f"Replay buffer capacity {_dflt('buffer_size')}."
    ),
    checkpoint_every: int = typer.Option(
        None, min=1, help=f"Checkpoint every K episodes {_dflt('checkpoint_every')}."
    ),
    max_env_steps: int = typer.Option(None, min=1, help="Stop after this many environment steps."),
    log_every: int = typer.Option(
        None,
        min=1,
        help="Write the training scalars (scalars.csv, TensorBoard under tb/) every this many "
        f"steps {_dflt('log_every')}.",
    ),
    settings: list[str] = SET,
    out_dir: Path = typer.Option(
        None, "--out", help="Run directory (default: results/<experiment>/<task>/<algo>/seed-<n>)."
    ),
    experiment: str = typer.Option("default", help="Experiment name of the default run directory."),
    resume: bool = typer.Option(False, help="Continue the interrupted run in the run directory."),
    force: bool = typer.Option(False, help="Replace a finished or unfinished run."),
    storage: str = STORAGE,
    wandb: str = WANDB,
    threads: int = typer.Option(None, min=1, help=f"Torch threads {_dflt('threads')}."),
    device: str = typer.Option(None, help="cpu (default) or cuda."),
    compile_update: bool = typer.Option(
        None,
        "--compile/--no-compile",
        help=f"torch.compile the SAC update (~40 s once, faster after) {_dflt('compile')}.",
    ),
) -> None:
    """Train an agent with the two-phase protocol (exploration, then task)."""
    from safex_cli.config import parse_assignments
    from safex_cli.progress import say
    from safex_cli.train import start_run

    r = start_run(
        task,
        algo,
        safety,
        seed,
        profile,
        out_dir,
        experiment,
        resume,
        force,
        settings=parse_assignments(settings or []),
        storage=storage,
        wandb=wandb,
        episodes_per_phase=episodes_per_phase,
        warmup_steps=warmup_steps,
        batch_size=batch_size,
        buffer_size=buffer_size,
        checkpoint_every=checkpoint_every,
        log_every=log_every,
        max_env_steps=max_env_steps,
        threads=threads,
        device=device,
        compile=compile_update,
        demos=demos,
        safety_model=safety_model,
        announce=say,
    )
    if r.finished:
        out.print(f"finished {r.path}: {r.episodes} episodes, {r.env_steps} environment steps")
    else:
        err = Console(stderr=True)
        err.print(f"stopped {r.path} after {r.episodes} episodes: continue with --resume")
        sys.exit(130)


@app.command("pretrain")
def pretrain_cmd(
    file: Path = typer.Argument(..., help="A labelled demonstration file."),
    epochs: int = typer.Option(_default("pretrain_epochs"), min=1, help="Training epochs."),
    val_every: int = typer.Option(
        _default("val_every"), min=1, help="Validate every this many epochs; the best is kept."
    ),
    batch_size: int = typer.Option(_default("pretrain_batch_size"), min=1, help="Minibatch."),
    lr: float = typer.Option(_default("pretrain_lr"), min=0, help="Adam learning rate."),
    val_episodes: int = typer.Option(10, min=1, help="Episodes held out for validation."),
    seed: int = typer.Option(0, min=0, help="Seed of the split and the initialisation."),
    out_file: Path = typer.Option(
        None,
        "--out",
        help="Model file (default: data/models/<demo file>/safety.pt); "
        "pretrain.csv and pretrain.png are written beside it.",
    ),
    threads: int = typer.Option(
        _default("threads"),
        min=1,
        help="Torch threads (as safex train's); they change the numbers, so a model is reused "
        "only when pretrained with the same threads.",
    ),
) -> None:
    """Pretrain the safety model on demonstrations, keeping the best validation checkpoint.

    A file whose demonstrator did not finish training, or whose recording was stopped before
    its episodes, is refused (with the command that records it whole). Input dimensions that
    never move in the demonstrations are left unscaled (docs/methods.md): their count is
    printed."""
    from safex_cli.safety.model import pretrain

    r = pretrain(
        file, epochs, val_every, val_episodes, seed, out_file, batch_size, lr, threads=threads
    )
    folder = r.model_path.parent
    out.print(
        f"wrote {r.model_path} (best validation loss {r.best_val_loss:.3e} at epoch "
        f"{r.best_epoch}; it orders the validation states by their distance from the end with "
        f"rank correlation {r.val_rank_corr:+.2f}; {r.constant_dims} input dimensions constant "
        f"in the demonstrations, left unscaled), {folder / 'pretrain.csv'}, "
        f"{folder / 'pretrain.png'}"
    )


def _print_grid(results: list[dict]) -> int:
    """One line per run, a count per status; the exit status: 130 if the grid was stopped, 1 if
    a run failed (after the others finished), else 0."""
    from safex_cli.grid import STATUSES

    for r in results:
        reason = f": {r['reason']}" if r.get("reason") else ""
        where = r.get("where") or r["out"]
        n = r.get("episodes")  # None: the run did not play here (skipped, failed, ...)
        count = f" ({n} episodes)" if n is not None else ""
        print(f"{r['status']:11s} {where}{count}{reason}")
    counts = {s: sum(r["status"] == s for r in results) for s in STATUSES}
    print(", ".join(f"{v} {k}" for k, v in counts.items() if v or k in ("done", "failed")))
    if counts["interrupted"] or counts["not started"]:
        Console(stderr=True).print(
            f"stopped: {counts['interrupted']} runs interrupted at a checkpoint, "
            f"{counts['not started']} not started; run the same command again to resume them."
        )
        return 130
    return 1 if counts["failed"] else 0


DRY_RUN = typer.Option(
    False,
    "--dry-run",
    help="Print what the grid would cost (runs, environment steps, core-hours from a short "
    "calibration here, disk) and run nothing.",
)


def _print_cost(spec) -> None:
    from safex_cli.cost import demo_steps, grid_cost, size
    from safex_cli.machine import cpu_model

    cores = os.cpu_count() or 1
    from safex_cli.grid import round_seeds

    cells, lines = round_seeds(spec)  # a grid in rounds: where each cell stands
    for line in lines:
        out.print(line, highlight=False, markup=False)
    out.print(f"calibrating on {cpu_model()} (one thread per run) ...")
    costs = grid_cost(spec, cells=cells)
    if not costs:
        out.print("nothing to run: every cell is decided, or its runs are finished")
        return
    table = Table("task", "row", "runs", "steps/run", "steps/s", "core-hours", "disk/run")
    for c in costs:
        row = f"{c.algo}{'+safety' if c.safety else ''}"
        table.add_row(
            c.task, row, str(c.runs), f"{c.steps_per_run:,}", f"{c.steps_per_second:.0f}",
            f"{c.core_hours:.2f}", size(c.disk_per_run),
        )  # fmt: skip
    out.print(table)
    runs = sum(c.runs for c in costs)
    steps = sum(c.runs * c.steps_per_run for c in costs) + demo_steps(spec)
    hours = sum(c.core_hours for c in costs)
    disk = sum(c.runs * c.disk_per_run for c in costs)
    memory = max(c.memory_per_run for c in costs)
    out.print(
        f"{runs} runs, about {steps:,} environment steps (demonstrators included), "
        f"{hours:.1f} core-hours: {hours / cores:.1f} hours on this machine's {cores} cores; "
        f"{size(disk)} of checkpoints and buffers (at the peak of a checkpoint write: the new "
        f"one, the current one and the one before it); {size(memory)} of replay "
        "buffer per running run. Steps assume the episode lengths of the paper's Table 1 (an "
        "upper end for profiles shorter than the paper's); speeds are eager updates (--compile "
        "makes them faster)."
    )


def _csv(value: str | None, cast=str, option: str = "") -> list | None:
    if value is None:
        return None
    try:
        return [cast(v.strip()) for v in value.split(",") if v.strip()]
    except ValueError:
        raise SafexError(f"{option} takes comma-separated integers, not '{value}'.") from None


@app.command("grid")
def grid_cmd(
    tasks: str = typer.Option(None, help="Comma-separated tasks, e.g. hopper,walker2d."),
    algos: str = typer.Option(
        None,
        help=f"Comma-separated algorithms, of {_algos()} (default: the paper's sac, proto, l2e).",
    ),
    seeds: str = typer.Option(None, help="Comma-separated seeds (0)."),
    rounds: str = typer.Option(
        None,
        help="Run in rounds under the stopping rule (docs/statistics.md): the looks, seeds per "
        "arm, e.g. 3,5,8 (or 'looks' in --config; with 'margin_pct', default 10, 'level', 0.95, "
        "and 'metric', exp_length, or acc_reward for the question of a cost). Each call runs "
        "the next round: the first look's seeds, then only the undecided "
        "cells' next seeds; called when every cell is decided, it runs nothing. The family is "
        "the grid's tasks x algorithms, or the 'cells' its --config declares.",
    ),
    profile: str = typer.Option(None, help=f"{_profiles()} (default: quick)."),
    experiment: str = typer.Option(
        None, help="Results go to results/<experiment>/ (default: default)."
    ),
    episodes_per_phase: int = typer.Option(None, min=1, help="Override the profile's episodes."),
    settings: list[str] = SET,
    config: Path = typer.Option(
        None, help="A TOML file with these keys and a [set] table of settings (flags win)."
    ),
    only: str = typer.Option(
        None,
        help="Comma-separated cells (algo/task, e.g. sac/humanoid) of the grid: only their runs "
        "start in this call, the others wait for a later one (for a machine whose hours allow "
        "only some runs to finish); in rounds, the rule and its family stay the grid's.",
    ),
    models_dir: Path = typer.Option(
        None,
        help="Take each task's pretrained safety model from DIR/<task>/safety.pt (as safex "
        "pretrain writes them) and record and pretrain nothing (or 'models_dir' in --config).",
    ),
    executor: str = typer.Option("local", help="local (a process pool) or ray."),
    workers: int = typer.Option(None, min=1, help="Runs side by side (cores)."),
    address: str = typer.Option(None, help="With --executor ray: an existing cluster's address."),
    storage: str = STORAGE,
    retries: int = typer.Option(
        2, min=0, help="With --executor ray: times a run whose worker died is tried again."
    ),
    wandb: str = WANDB,
    dry_run: bool = DRY_RUN,
) -> None:
    """Run tasks x algorithms x {plain, +safety} x seeds; finished runs are skipped."""
    from safex_cli.config import parse_assignments

    flags = dict(  # before the grid's import (torch and every learner): a typo answers at once
        tasks=_csv(tasks),
        algos=_csv(algos),
        seeds=_csv(seeds, int, "--seeds"),
        looks=_csv(rounds, int, "--rounds"),
        only=_csv(only),
        models_dir=None if models_dir is None else str(models_dir),
    )
    from safex_cli.grid import load_spec, run_grid

    spec = load_spec(
        config,
        **flags,
        profile=profile,
        experiment=experiment,
        episodes_per_phase=episodes_per_phase,
        set=parse_assignments(settings or []),
        storage=storage,
        wandb=wandb,
    )
    if dry_run:
        return _print_cost(spec)
    from safex_cli.cost import grid_price
    from safex_cli.progress import say

    def announce(cells: dict) -> None:
        say(grid_price(spec, cells))

    results = run_grid(spec, executor, workers, address, retries=retries, announce=announce)
    sys.exit(_print_grid(results))


@app.command("settings")
def settings_cmd(
    profile: str = typer.Option(None, help=f"Show the values of a profile: {_profiles()}."),
) -> None:
    """Every setting 'safex train --set KEY=VALUE' and a grid's [set] table accept."""
    from safex_cli.config import PROFILES, default_of, settable
    from safex_cli.errors import unknown

    if profile is not None and profile not in PROFILES:
        raise unknown("profile", profile, PROFILES)
    table = Table("key", "default" if profile is None else profile, "what it is")
    for s in settable():
        table.add_row(s.key, str(default_of(s.key, profile)), s.help)
    table.add_row(
        "env_kwargs.<name>",
        "",
        "A keyword argument of the environment (gym.make), a TOML literal (e.g. "
        "env_kwargs.healthy_reward=0), checked against its constructor; the step cap is fixed. "
        "Fixed on resume; the safety model's demonstrations must have been made with the same.",
    )
    out.print(table)


@app.command("report")
def report_cmd(
    results: str = typer.Argument(
        ..., help="A results folder (results/quick) or a --storage URI (s3://bucket/prefix)."
    ),
    out_dir: Path = typer.Option(None, "--out", help="Where to write (default: <results>/report)."),
    compare_paper: bool = typer.Option(False, help="Put the paper's Table 1 beside ours."),
    window: int = typer.Option(10, min=1, help="Smoothing window of the figures, in episodes."),
    scalar: list[str] = typer.Option(
        None,
        metavar="TAG",
        help="Add a figure of a training scalar of scalars.csv, e.g. losses/critic (repeatable).",
    ),
    keep_runs: bool = typer.Option(
        False,
        help="Also copy each finished run's config.json, episodes.csv, scalars.csv and done to "
        "<out>/runs/ (their layout kept), so that `safex report <out>/runs` regenerates the "
        "tables and figures: how a result is published.",
    ),
    figures: bool = typer.Option(
        True,
        help="Draw the figures; --no-figures writes the tables alone, in a fraction of the time.",
    ),
    models: Path = typer.Option(
        None,
        help="The experiment's pretrained models (<task>/safety.pt, as pretrain writes them): "
        "the cell pages of an experiment in rounds give how often the shaping used predictions "
        "above each model's largest training label.",
    ),
    replays: Path = typer.Option(
        None,
        help="Published runs whose exploration phase these runs play again (an experiment on "
        "the task phase: docs/results/paper-explore/runs): the report checks, run by run, that "
        "the phase repeats their episodes, beside the CPUs that made both.",
    ),
) -> None:
    """Table 1 (md, tex, csv), the exploration-length change, Figures 2-3, and report.md."""
    from safex_cli.report.render import make_report

    if models is not None and not models.is_dir():
        raise SafexError(f"--models {models} is not a folder of <task>/safety.pt.")
    report = make_report(
        results, out_dir, compare_paper, window, scalar or [], keep_runs=keep_runs,
        figures=figures, models=models, replays=replays,
    )  # fmt: skip
    for note in report.notes:
        Console(stderr=True).print(f"note: {escape(note)}", highlight=False)
    for name, path in report.files.items():
        out.print(f"{name:10s} {path}")


@app.command("page")
def page_cmd(
    pages: list[Path] = typer.Argument(
        ..., help="Results pages (README.md) whose generated blocks to fill."
    ),
) -> None:
    """Fill each results page's generated blocks from the files they name (a report's
    results.md, a table, a comparison): the part of a page no one types."""
    from safex_cli.report.page import fill

    for page in pages:
        if not page.is_file():
            raise SafexError(f"{page} is not a file.")
        used = fill(page)
        blocks = f"{len(used)} block{'s' if len(used) != 1 else ''}"
        out.print(f"{page}: {blocks} from {', '.join(used)}")


@app.command("compare")
def compare_cmd(
    baseline: str = typer.Argument(
        ..., help="A folder of finished runs of one task: the baseline (e.g. plain SAC)."
    ),
    arms: list[str] = typer.Argument(
        ..., help="Folders of finished runs of the same task, one per arm; NAME=FOLDER names one."
    ),
    out_dir: Path = typer.Option(
        Path("comparison"), "--out", help="Where comparison.md and comparison.csv go."
    ),
    scalar: list[str] = typer.Option(
        None,
        metavar="TAG",
        help="Add one figure of a training scalar of every arm that logged it, e.g. "
        "safety/rank_corr (repeatable).",
    ),
    figures: bool = typer.Option(
        True, help="Draw the scalars' figures; --no-figures writes the tables alone."
    ),
    looks: str = typer.Option(
        None,
        help="Also decide each arm by the stopping rule (docs/statistics.md) with these looks, "
        "seeds per arm, e.g. 3,5,8 (those its seeds were run by): the family is the arms; each "
        "arm's decision, seeds, sequential interval and the smallest margin it lies inside.",
    ),
    margin: float = typer.Option(
        10.0, min=0, help="With --looks: the equivalence margin, in % (+-)."
    ),
    level: float = typer.Option(
        0.95, min=0.5, max=0.999, help="With --looks: the level over the family of arms."
    ),
) -> None:
    """Several arms against one baseline (ablations), adjusted for the many comparisons:
    Dunnett's test, or paired t tests with Holm's adjustment where the arms share their
    random numbers with the baseline."""
    from safex_cli.report.render import make_comparison

    rule = None
    if looks is not None:
        rule = (tuple(_csv(looks, int, "--looks")), margin, level)
    path = make_comparison(baseline, arms, out_dir, scalar or [], figures, rule)
    out.print(path.read_text(), highlight=False, markup=False)
    out.print(f"wrote {path} and {path.with_suffix('.csv')}")


@app.command("reproduce")
def reproduce_cmd(
    profile: str = typer.Option(
        "quick",
        help="quick (one task, minutes), medium (two tasks, SAC, 5 seeds: under 100 minutes "
        "on 2 cores), medium-table1 (the paper's whole Table 1 at the medium scale: its three "
        "algorithms on its four tasks, 5 seeds), paper (days) or paper-explore (the paper's "
        "exploration phase alone, its settings, demonstrations and seeds).",
    ),
    executor: str = typer.Option("local", help="local or ray."),
    workers: int = typer.Option(None, min=1, help="Runs side by side (cores)."),
    dry_run: bool = DRY_RUN,
) -> None:
    """The whole pipeline: demonstrations, pretraining, the grid, the report."""
    from safex_cli.grid import reproduce_spec, run_grid
    from safex_cli.report.render import make_report

    spec = reproduce_spec(profile)
    if dry_run:
        return _print_cost(spec)
    code = _print_grid(run_grid(spec, executor, workers))
    if code == 130:
        sys.exit(code)
    files = make_report(Path(spec.results) / spec.experiment, compare_paper=True).files
    out.print(
        f"Table 1:  {files['table_md']}\nFigure 2: {files['figure2']}\n"
        f"Figure 3: {files['figure3']}\nreport:   {files['report']}"
    )
    sys.exit(code)


def main() -> None:
    """Entry point: user errors become one sentence on stderr and exit status 2."""
    try:
        from safex_cli.config import threads_env_error

        if why := threads_env_error():
            raise SafexError(why)
        # Outside standalone mode typer returns an Exit's code instead of exiting, and turns a
        # KeyboardInterrupt into Exit(130): a second Ctrl-C on a run arrives here as 130.
        code = app(standalone_mode=False)
    except SafexError as e:
        Console(stderr=True).print(
            f"[red]error:[/red] {escape(str(e))}", highlight=False, soft_wrap=True
        )
        sys.exit(2)
    except Interrupted as e:  # the work says itself how it goes on
        Console(stderr=True).print(escape(str(e)), highlight=False, soft_wrap=True)
        sys.exit(130)
    except KeyboardInterrupt:
        code = 130
    except typer.Exit as e:
        sys.exit(e.exit_code)
    except typer.Abort:
        sys.exit(1)
    except Exception as e:
        if isinstance(e, _click_errors()):  # a usage error: click's usage line and message
            e.show()
            sys.exit(e.exit_code)
        raise
    if code == 130:
        Console(stderr=True).print(
            "interrupted: a run goes on from its last checkpoint with --resume, a grid with the "
            "same command"
        )
    if isinstance(code, int):
        sys.exit(code)


def _click_errors() -> tuple[type, ...]:
    """Click's exception class, and that of the copy of click typer vendors (typer 0.29 raises
    its own, ``typer._click``), so that usage errors are caught whichever raised them."""
    import click

    errors: tuple[type, ...] = (click.ClickException,)
    try:
        from typer._click.exceptions import ClickException
    except ImportError:  # a typer that uses click itself
        return errors
    return (*errors, ClickException)
