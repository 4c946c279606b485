"""The floor benchmark runs, and records the products each module really computes."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pandas as pd
import torch

from bench.floor import RecordProducts, product_shape, replayer
from safex_cli.safety.learner_fast import FastSafetyLearner, FastSafetyModel

ROOT = Path(__file__).resolve().parent.parent


def bench(script: str, *args: str) -> str:
    """What ``python bench/SCRIPT.py ARGS`` prints, run from the repository root."""
    cmd = [sys.executable, f"bench/{script}.py", *args]
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, check=True).stdout


def test_recorder_sees_the_safety_steps_forward_and_backward_products():
    learner = FastSafetyLearner(FastSafetyModel(obs_dim=11))
    obs = torch.randn(256, 11)
    with RecordProducts() as rec:
        learner.step(obs, torch.rand(256), torch.ones(256))
    shapes = sorted(product_shape(call)[0] for call in rec.calls)
    # forward: 3 layers; backward: 3 weight gradients and 2 input gradients (none for the input)
    assert len(shapes) == 8, shapes
    assert shapes.count("1 x 256 x 256 x 256") == 3  # the hidden layer: forward, dW, dX
    flops = sum(product_shape(call)[1] for call in rec.calls)
    assert 95e6 < flops < 110e6  # about 100 MFLOP, as the README says
    replayer(rec.calls, torch.float32)()  # the products replay on fresh tensors
    replayer(rec.calls, torch.bfloat16)()


def test_floor_bench_prints_a_row_per_module():
    out = bench("floor", "--rounds", "1", "--calls", "2", "--no-compile")
    for module in ("safety", "proto", "l2e"):
        row = next(
            line for line in out.splitlines() if line.startswith(module) and "target" in line
        )
        assert row.count("ms") == 4, row  # SAC step, measured, two floors


def test_scalars_bench_prints_the_cost_of_each_learner():
    out = bench("scalars", "--pairs", "4", "--warmup", "2", "--only", "sac,l2e")
    assert "CPU:" in out
    for name in ("sac", "l2e"):
        row = next(line for line in out.splitlines() if line.startswith(name))
        assert row.count("ms") == 3 and "%" in row, row  # off, on, SB3's step; the cost


def test_pack_bench_finds_packed_updates_identical_to_updates_alone():
    """bench/pack.py's stacked agents, from the same weights, batches and noise, hold the
    weights of the agents updated alone (bit for bit on the BLAS this was written on; within
    float rounding wherever the library batches its products differently), and it prints a
    row per pack size."""
    args = ["--packs", "1,3", "--rounds", "1", "--calls", "1", "--check", "3"]
    out = bench("pack", *args)
    same = re.search(
        r"after 3 updates: (\d+) of (\d+) weight tensors bit-identical, largest difference (\S+)",
        out,
    )
    assert same and same[2] == "36", out  # 3 agents x (6 actor + 6 critic tensors)
    assert float(same[3]) < 1e-6, out  # an Adam step moves a weight by up to 3e-4
    rows = [line.split() for line in out.splitlines() if re.match(r"\s+[13]\s+\d", line)]
    assert [r[0] for r in rows] == ["1", "3"] and all(r[-1].endswith("x") for r in rows), out


def test_table_floor_bench_prices_a_published_slice_from_its_logged_steps():
    """A row per arm, its step and floor times measured, its steps those of the published runs.
    (Whether the floor lies below the step is the bench's finding, not a test's: one round on
    a noisy machine once timed an idp floor at 13.5 ms against a step of 11.5.)"""
    out = bench("table_floor", "--only", "idp:sac", "--rounds", "1")
    assert "CPU:" in out
    pattern = (
        r"^idp +(\S+) +step +([\d.]+)/ *([\d.]+) ms, floor +([\d.]+)/ *([\d.]+) ms.* (\d+) steps"
    )
    rows = {m[1]: m for m in re.finditer(pattern, out, re.M)}
    published = ROOT / "docs/results/table1-medium/runs/idp"
    assert set(rows) == {"sac", "sac+safety"}, out
    for arm, m in rows.items():
        step, floor = [float(m[2]), float(m[3])], [float(m[4]), float(m[5])]
        assert all(t > 0 for t in (*floor, *step)), m[0]
        logs = (published / arm).glob("seed-*/episodes.csv")
        assert int(m[6]) == sum(pd.read_csv(log).length.sum() for log in logs)  # warm-ups too
    assert re.search(r"the table on 2 workers: floor [\d.]+ h", out), out


def test_sequential_bench_runs_both_rules_on_every_scenario():
    """A row per scenario with both rules' shares in [0, 1] and seeds within the looks; the
    paper-sized change is found by both on these few experiments."""
    text = bench("sequential", "--experiments", "4")
    assert "cores" in text.splitlines()[0]  # the CPU beside the figures
    rows = [
        line.split("|")[1:-1]
        for line in text.splitlines()
        if line.startswith("| ") and "---" not in line
    ][1:]
    assert len(rows) == 8
    for name, *cells in rows:
        shares = [float(cells[i]) for i in (0, 1, 2, 4, 5)]
        assert all(0 <= s <= 1 for s in shares) and 3 <= float(cells[3]) <= 9, (name, cells)
        if "+60%" in name:
            assert float(cells[0]) == 1.0 and float(cells[4]) == 1.0, (name, cells)


def test_backends_bench_times_each_learners_plain_module_and_backend():
    out = bench("backends", "--rounds", "2", "--updates", "2", "--no-compile", "--no-runs",
                "--only", "sac,l2e")  # fmt: skip
    assert "CPU:" in out
    for algo in ("sac", "l2e"):
        row = next(line for line in out.splitlines() if line.startswith(algo))
        times = [float(v) for v in re.findall(r"([\d.]+) ms \[", row)]
        assert len(times) == 2 and all(t > 0 for t in times), row  # plain, backend
        assert re.search(r"backend vs plain: [\d.]+x", row), row


def test_repeat_run_plays_a_run_again_with_this_checkouts_code_and_finds_the_same_episodes(
    tmp_path,
):
    """A smoke run (both phases, updates from step 64) played again to step 120 with this
    checkout's code: the same episodes; then the published log with one cell changed: named."""
    run = tmp_path / "hopper" / "sac" / "seed-0"
    train = [sys.executable, "-m", "safex_cli", "train", "--task", "hopper", "--profile", "smoke"]
    subprocess.run([*train, "--out", str(run)], cwd=ROOT, capture_output=True, check=True)
    log = pd.read_csv(run / "episodes.csv")
    assert log.env_steps.iloc[-1] > 120 > 64  # the repeat stops inside it, past the warm-up
    out = bench("repeat_run", str(run), "--steps", "120", "--code", "here")
    assert "code: published " in out and "repeated with this checkout's" in out, out
    assert re.search(r"the same episodes: all \d+ \(to step \d+\) equal", out), out
    log.loc[1, "length"] += 1
    log.to_csv(run / "episodes.csv", index=False)
    out = bench("repeat_run", str(run), "--steps", "120", "--code", "here")
    assert "they differ from episode 1 of " in out and "length (" in out, out


def test_repeat_run_compares_configs_setting_by_setting_and_lists_the_added_ones():
    from bench.repeat_run import differences

    run = {"seed": 0, "shaping": {"lr": 0.1, "clip": False}, "sac": {"tau": 0.005}}
    again = {"seed": 0, "shaping": {"lr": 0.1, "clip": False, "form": "paper"},
             "sac": {"tau": 0.01}, "val_episodes": 10}  # fmt: skip
    assert differences(run, again) == (["sac.tau"], ["val_episodes=10", "shaping.form='paper'"])
