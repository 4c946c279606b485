"""Does a change of the code change what runs compute? The same short runs made by two commits
side by side on this machine, their episode logs and training scalars compared row for row
(every column but the wall clock and the steps per second): a refactor must leave them equal;
a golden file would fail on another CPU.

    .venv/bin/python bench/same_runs.py BEFORE [AFTER] [--runs NAME ...]   (AFTER: the working tree)

Each commit is checked out into a temporary git worktree and run with this virtual environment;
the runs are smoke-sized (a few hundred steps past warm-up), of every registered algorithm plain
(``RUNS``, from the registry: an algorithm BEFORE lacks is left out, and said so), of SAC's plain
module (``impl=reference``), of SAC with the safety model, eager and compiled, and of L2E with
it compiled, as the paper profile runs it (the module eager between compiled parts; one
demonstration file and model, made once by BEFORE, shared), on Hopper, one thread each, one after
another; and the pretraining itself (both commits pretrain on the same file: the same weights and
the same loss history).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pandas as pd

from safex_cli.algorithms import REGISTRY
from safex_cli.machine import cpu_id_text, cpu_identity, cpu_model
from safex_cli.tags import read_scalars

ROOT = Path(__file__).resolve().parents[1]
# (name, algo, safety, options): every registered algorithm plain, SAC's plain module, and SAC
# with the safety model eager and compiled (the paper's profiles compile the update with the
# shaping inside it, which computes otherwise than an eager step)
RUNS = [
    *[(name, name, False, []) for name in REGISTRY],
    ("sac reference", "sac", False, ["--set", "impl=reference"]),
    ("sac+safety", "sac", True, []),
    ("sac+safety compiled", "sac", True, ["--compile"]),
    ("l2e+safety compiled", "l2e", True, ["--compile"]),
]
SETTINGS = [
    "--profile",
    "smoke",
    "--episodes-per-phase",
    "6",
    "--threads",
    "1",
    "--set",
    "log_every=25",
]


def tree(commit: str | None, where: Path) -> Path:
    """A worktree of ``commit`` (None: this working tree itself)."""
    if commit is None:
        return ROOT
    subprocess.run(["git", "-C", ROOT, "worktree", "add", "-f", "--detach", where, commit],
                   check=True, capture_output=True)  # fmt: skip
    return where


def safex(code: Path, *args, cwd: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(code), "CI": "true"}
    cmd = [sys.executable, "-m", "safex_cli", *map(str, args)]
    done = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed in {code}:\n{done.stderr[-2000:]}")


def same_model(a: Path, b: Path) -> bool:
    """Two pretrainings made the same model: weights, statistics and loss history."""
    import torch

    saved = [torch.load(f, weights_only=True) for f in (a, b)]
    weights = [s["state_dict"] for s in saved]
    same = weights[0].keys() == weights[1].keys()
    same = same and all(torch.equal(weights[0][k], weights[1][k]) for k in weights[0])
    history = [pd.read_csv(f.parent / "pretrain.csv") for f in (a, b)]
    return same and history[0].equals(history[1])


def registered(code: Path, algo: str) -> bool:
    """Whether the commit in ``code`` registers ``algo`` (read, not imported: one interpreter
    imports one tree)."""
    return f'Algorithm("{algo}"' in (code / "safex_cli" / "algorithms.py").read_text()


def differences(before: pd.DataFrame, after: pd.DataFrame) -> str:
    """Where two logs of the same shape differ: each column's largest relative difference."""
    if before.shape != after.shape or list(before) != list(after):
        return f"shapes {before.shape} and {after.shape}"
    out = []
    for col in before:
        a, b = (pd.to_numeric(log[col], errors="coerce") for log in (before, after))
        if a.equals(b):
            continue
        rel = ((a - b).abs() / a.abs().clip(lower=1e-12)).max()
        out.append(f"{col} (largest relative difference {rel:.1e})")
    return ", ".join(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("before")
    parser.add_argument("after", nargs="?")
    parser.add_argument("--runs", nargs="+", metavar="NAME", choices=[r[0] for r in RUNS],
                        help="only these runs (all by default)")  # fmt: skip
    args = parser.parse_args()
    cpu = f"{cpu_model()}, {cpu_id_text(cpu_identity())}"
    print(f"{args.before} against {args.after or 'the working tree'} on {cpu}")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        codes = [tree(args.before, tmp / "before"), tree(args.after, tmp / "after")]
        work = tmp / "work"
        work.mkdir()
        demos = work / "hopper.h5"
        safex(codes[0], "record-demos", "hopper", "--policy", "random", "--episodes", "12",
              "--out", demos, "--threads", "1", cwd=work)  # fmt: skip
        model_file = work / "safety.pt"
        for code, out in zip(codes, (model_file, work / "after-model" / "safety.pt"), strict=True):
            safex(code, "pretrain", demos, "--epochs", "20", "--val-every", "10",
                  "--out", out, "--threads", "1", cwd=work)  # fmt: skip
        unequal = int(not same_model(model_file, work / "after-model" / "safety.pt"))
        print(f"{'pretrain':20s} 20 epochs: {'DIFFERENT' if unequal else 'the same'}")
        for name, algo, safety, options in RUNS:
            if args.runs and name not in args.runs:
                continue
            if not registered(codes[0], algo):
                print(f"{name:20s} not in {args.before}: nothing to compare")
                continue
            logs = []
            for side, code in zip(("before", "after"), codes, strict=True):
                out = work / side / name.replace(" ", "-")
                extra = ["--safety", "--safety-model", model_file] if safety else []
                safex(code, "train", "--task", "hopper", "--algo", algo, *SETTINGS, *extra,
                      *options, "--out", out, cwd=work)  # fmt: skip
                # a renamed tag is the same scalar (safex_cli/tags.py)
                scalars = read_scalars(out / "scalars.csv").drop(columns="charts/SPS")
                logs.append((pd.read_csv(out / "episodes.csv").drop(columns="wall_s"), scalars))
            same = [a.equals(b) for a, b in zip(*logs, strict=True)]
            unequal += not all(same)
            verdict = "the same" if all(same) else "DIFFERENT: " + "; ".join(
                f"{what}: {differences(a, b)}"
                for what, a, b, ok in zip(("episodes", "scalars"), *logs, same, strict=True)
                if not ok
            )
            print(f"{name:20s} {len(logs[0][0])} episodes, {int(logs[0][0].length.sum())} steps, "
                  f"{len(logs[0][1])} rows of scalars: {verdict}")  # fmt: skip
        for code in codes:
            if code != ROOT:
                subprocess.run(["git", "-C", ROOT, "worktree", "remove", "--force", code],
                               capture_output=True)  # fmt: skip
    raise SystemExit(1 if unequal else 0)


if __name__ == "__main__":
    main()
