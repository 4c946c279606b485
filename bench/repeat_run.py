"""Does a run repeated on another machine give the same episodes? A published run's first steps
played again here, from the commit that made it, and its episode log compared row for row (every
column but the wall clock) with the published one.

    .venv/bin/python bench/repeat_run.py RUN [--steps N] [--safety-model MODEL] [--out FILE]
        [--code here] [--profile NAME]

RUN is a run folder (its ``config.json``, ``episodes.csv`` and ``provenance.json``); the repeat
runs from a git worktree at the commit its ``provenance.json`` names, with this virtual
environment, to ``--steps`` environment steps (by default 20,000: 15,000 updates past the
paper's 5,000 warm-up steps), and is checked to be the same run (its ``config.json`` equal to
RUN's but for ``max_env_steps``). It prints both machines (CPU and boot) and the first episode
that differs, or that the whole prefix is equal (with ``--out``, also into FILE, as Markdown,
for a results page to cite). A +safety run needs its pretrained model.

``--code here`` plays it with this checkout's safex instead: whether today's code computes
what the run's commit did (a refactor must not change a run). ``--profile NAME`` plays it
under another profile, its phases too (an experiment on the task phase plays a published
exploration run again under ``paper``); every other setting must still agree.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from safex_cli.machine import cpu_id_text  # noqa: E402
from safex_cli.provenance import provenance  # noqa: E402
from safex_cli.report.replays import IGNORED, first_difference, text_log  # noqa: E402


def worktree(commit: str, scratch: Path) -> Path:
    """A worktree of ``commit`` under ``scratch``, with this virtual environment."""
    tree = scratch / f"safex-{commit[:12]}"
    subprocess.run(
        ["git", "-C", str(ROOT), "worktree", "add", "-f", "--detach", str(tree), commit],
        check=True, capture_output=True,
    )  # fmt: skip
    (tree / ".venv").symlink_to(ROOT / ".venv")
    return tree


def differences(run: dict, again: dict, prefix: str = "") -> tuple[list[str], list[str]]:
    """The settings (dotted) whose values differ between a run's config and its repeat's, and
    those only the repeat's has (settings added since the run's code, at their defaults)."""
    differ, added = [], [f"{prefix}{k}={again[k]!r}" for k in again if k not in run]
    for key, value in run.items():
        if isinstance(value, dict) and isinstance(again.get(key), dict):
            d, a = differences(value, again[key], f"{prefix}{key}.")
            differ, added = differ + d, added + a
        elif again.get(key) != value:
            differ.append(prefix + key)
    return differ, added


def repeat(
    run: Path, steps: int, model: Path | None, scratch: Path, here: bool, profile: str | None
) -> tuple[Path, list[str]]:
    """Play ``run``'s first ``steps`` steps again into a folder under ``scratch``: with the
    run's commit, or (``here``) this checkout's; under its profile, or ``profile``. Returns the
    repeat's folder and the settings only its code has (``differences``)."""
    cfg = json.loads((run / "config.json").read_text())
    commit = json.loads((run / "provenance.json").read_text())["segments"][0]["commit"]
    tree = ROOT if here else worktree(commit.removesuffix("+dirty"), scratch)
    out = scratch / "repeat"
    phases = [] if profile else ["--set", f"phases={cfg['phases']}"]  # else the profile's
    cmd = [
        str(ROOT / ".venv/bin/python"), "-m", "safex_cli", "train", "--task", cfg["task"],
        "--algo", cfg["algo"], "--seed", str(cfg["seed"]), "--profile", profile or cfg["profile"],
        *phases, "--threads", str(cfg["threads"]), "--max-env-steps", str(steps), "--out", str(out),
    ]  # fmt: skip
    if cfg["safety"]:
        if model is None:
            sys.exit(f"{run} is a +safety run: name its model with --safety-model.")
        cmd += ["--safety", "--safety-model", str(model)]
    env = {**os.environ, "PYTHONPATH": str(tree)}  # the commit's safex, not this checkout's
    subprocess.run(cmd, cwd=tree, env=env, check=True, stdout=subprocess.DEVNULL)
    again = json.loads((out / "config.json").read_text())
    chosen = {"max_env_steps", *(("profile", "phases") if profile else ())}
    if cfg["safety"]:
        chosen.add("safety_model")  # its path: where this machine keeps the same file
    differs, added = differences(cfg, again)
    differs = [k for k in differs if k not in chosen]
    if differs:
        sys.exit(f"the repeat is not the same run: {', '.join(differs)} differ")
    return out, added


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--safety-model", type=Path)
    parser.add_argument("--out", type=Path, help="also write the result here, as Markdown")
    parser.add_argument("--code", choices=("run", "here"), default="run",
                        help="the run's commit (a worktree), or this checkout's code")
    parser.add_argument("--profile", help="play it under this profile (and its phases)")
    args = parser.parse_args()
    said: list[str] = []

    def say(line: str) -> None:
        print(line)
        said.append(line)

    with tempfile.TemporaryDirectory() as scratch:
        out, added = repeat(args.run, args.steps, args.safety_model, Path(scratch),
                            args.code == "here", args.profile)  # fmt: skip
        published, here = text_log(args.run / "episodes.csv"), text_log(out / "episodes.csv")
        subprocess.run(["git", "-C", str(ROOT), "worktree", "prune"], check=False)
    made = json.loads((args.run / "provenance.json").read_text())["segments"][0]
    now = provenance()
    for who, seg in (("published", made), ("repeated here", now)):
        ident = seg.get("cpu_id")
        ident = cpu_id_text(ident) if isinstance(ident, dict) else ident
        say(f"{who}: {seg['cpu']}, {ident or 'cpu identity not recorded'}, "
              f"machine {seg.get('machine', 'not recorded')}, torch {seg['torch_cpu_capability']}")
    played = json.loads((args.run / "config.json").read_text())["profile"]
    say(f"code: published {str(made['commit'])[:12]}, repeated "
        + (f"with this checkout's, {str(now['commit'])[:12]}" if args.code == "here" else
           "with the same commit")
        + (f"; the repeat under profile {args.profile}, the run under {played}"
           if args.profile else ""))  # fmt: skip
    if added:
        say("settings the run's code did not have, the repeat's at their defaults: "
            + ", ".join(added))
    last = here.iloc[-1] if len(here) else None
    if last is not None and int(last.env_steps) == args.steps and last.terminated == "0" and (
        last.truncated == "0"
    ):  # the repeat's step budget ended it: the published run played it on
        say(f"the repeat's last episode, {last.episode}, was cut at step {args.steps} by its "
            "step budget: it is not compared")
        here = here.iloc[:-1]
    if len(here) > len(published):  # a budget past the published run's end
        say(f"the repeat played on past the published run's {len(published)} episodes: those "
            "are compared")
        here = here.head(len(published))
    prefix = published.head(len(here))
    steps = int(here.env_steps.astype(int).iloc[-1]) if len(here) else 0
    diff = first_difference(prefix, here)
    if diff is None:
        say(f"the same episodes: all {len(here)} (to step {steps}) equal, every column but "
              f"{', '.join(IGNORED)}")
    else:
        say(f"they differ from episode {diff.row} of {len(here)} (step "
              f"{int(here.env_steps.astype(int).iloc[diff.row])}), in "
              + ", ".join(f"{c} ({p} published, {h} here)" for c, (p, h) in diff.cells.items()))
        same_length = prefix.length.reset_index(drop=True).eq(here.length.reset_index(drop=True))
        if same_length.all():
            say(f"every episode's length is the same ({len(here)} episodes)")
        else:
            k = int(same_length.idxmin())
            say(f"the first episode of another length is {k} (step "
                  f"{int(here.env_steps.astype(int).iloc[k])})")
    if args.out is not None:
        head = f"# {args.run} played again to step {args.steps} (bench/repeat_run.py)"
        args.out.write_text("\n\n".join([head, *[f"- {line}" for line in said]]) + "\n")


if __name__ == "__main__":
    main()
