"""The least wall time Table 1 at the medium scale could take on this machine, from its own runs.

For each of the table's 24 arms (algorithm, task, with or without the safety model) a real run
is built from a published run's ``config.json`` (docs/results/table1-medium/runs) and stepped
past its warm-up. One training step of each phase (exploration, task) is then measured three
ways, each the least disturbed of interleaved rounds:

- **step**: ``Run.step()`` as training runs it (the policy's action, the MuJoCo step, the buffer
  write and sample, the update with its reward modules);
- **floor**: the MuJoCo step alone plus every matrix product of that training step (recorded
  by a dispatch mode, forward and backward, as bench/floor.py does) replayed alone on fresh
  tensors of the same shapes: the simulator and the arithmetic at the specified sizes, with
  nothing between them;
- the published runs' own steps: how many each of the 10 runs of the arm took in each phase
  (their ``episodes.csv``), and the seconds it logged (``wall_s``, on the CPU that ran it).

An arm's floor is its runs' steps times the per-step floors; a slice's floor on 2 workers is
half its two arms' (perfectly balanced workers), and the table's is the sum over slices. A floor
above a wall-time target says the target is below what this machine's BLAS and simulator allow
at these sizes, whatever the code around them does.

    python bench/table_floor.py [--rounds 15] [--only hopper:proto,...]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from floor import RecordProducts, per_call_ms, product_shape, replayer  # bench/floor.py

from safex_cli.config import config_from_dict
from safex_cli.demonstrators import record_demos
from safex_cli.envs import make_env
from safex_cli.machine import cpu_model
from safex_cli.safety.model import pretrain
from safex_cli.train import Run

RUNS = Path("docs/results/table1-medium/runs")
SLICES = [
    (t, a) for a in ("sac", "proto", "l2e") for t in ("hopper", "walker2d", "humanoid", "idp")
]


def published(task: str, arm: str) -> list[Path]:
    """The published runs of an arm: SAC's of Hopper and Walker2d are top-level seed folders."""
    root = RUNS / task / arm
    if arm == "sac" and not root.exists():
        root = RUNS / task
    return sorted(p for p in root.glob("seed-*") if (p / "episodes.csv").exists())


def phase_steps(run: Path) -> dict[str, float]:
    """A published run's environment steps per phase, its updates, and its logged seconds."""
    log = pd.read_csv(run / "episodes.csv")
    cfg = json.loads((run / "config.json").read_text())
    explore = int(log[log.phase == "explore"].length.sum())
    task = int(log[log.phase == "task"].length.sum())
    return {
        "explore_updates": max(explore - cfg["warmup_steps"], 0),
        "task_updates": task,
        "env_steps": explore + task,
        "wall_s": float(log.wall_s.iloc[-1]),
    }


def least_ms(timed: dict[str, Callable[[], object]], rounds: int, budget_s: float = 0.05):
    """ms per call of each, the least of interleaved rounds of about ``budget_s`` each."""
    calls = {}
    for name, fn in timed.items():  # warm up, and size each round to the budget
        t0 = time.perf_counter()
        for _ in range(3):
            fn()
        calls[name] = max(1, int(budget_s / ((time.perf_counter() - t0) / 3)))
    ms: dict[str, list[float]] = {k: [] for k in timed}
    for _ in range(rounds):
        for name, fn in timed.items():
            ms[name].append(per_call_ms(fn, calls[name]))
    return {k: min(v) for k, v in ms.items()}


def model_for(task: str, cfg, scratch: Path) -> str:
    """The slice's safety model if this checkout has it, else one of the same size made from
    12 random demonstrations (the floor depends on sizes, not weights)."""
    if Path(cfg.safety_model).exists():
        return cfg.safety_model
    out = scratch / f"{task}-model" / "safety.pt"
    if not out.exists():  # made once, for every algorithm's arm of the task
        demos = record_demos(task, episodes=12, seed=0, out=scratch / f"{task}.h5", progress=False)
        pretrain(demos, epochs=20, val_every=10, out=out, progress=False)
    return str(out)


def measure(task: str, arm: str, rounds: int, scratch: Path) -> dict[str, float]:
    """For one arm: ms of a MuJoCo step alone, and per phase the ms of a training step, of its
    matrix products alone, and their GFLOP."""
    cfg = config_from_dict(json.loads((published(task, arm)[0] / "config.json").read_text()))
    if cfg.safety:
        cfg = dataclasses.replace(cfg, safety_model=model_for(task, cfg, scratch))
    (scratch / f"{task}-{arm}").mkdir()
    run = Run(cfg, scratch / f"{task}-{arm}")
    env = run.env
    rng = np.random.default_rng(0)

    def train_step() -> None:
        terminated, truncated = run.step()
        if terminated or truncated:
            run.end_episode(terminated, truncated)
            run.obs, _ = env.reset()

    def sim_step() -> None:  # MuJoCo alone, on a second copy of the environment
        _, _, terminated, truncated, _ = sim.step(rng.uniform(low, high).astype(np.float32))
        if terminated or truncated:
            sim.reset()

    sim = make_env(cfg.env_id, env_kwargs=cfg.env_kwargs)
    sim.reset(seed=0)
    low, high = sim.action_space.low, sim.action_space.high
    while run.env_steps <= cfg.warmup_steps + 20:
        train_step()
    out = {"sim_ms": least_ms({"sim": sim_step}, rounds)["sim"]}
    for phase in ("explore", "task"):
        run.phase = phase
        run.rewards.set_phase(phase)
        with RecordProducts() as rec:
            train_step()
        out[f"{phase}_gflop"] = sum(product_shape(call)[1] for call in rec.calls) / 1e9
        products = replayer(rec.calls, torch.float32)
        t = least_ms({"step": train_step, "products": products}, rounds)
        out[f"{phase}_step_ms"], out[f"{phase}_products_ms"] = t["step"], t["products"]
    run.close()
    sim.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--rounds", type=int, default=15, help="interleaved rounds per measurement")
    ap.add_argument("--only", default="", help="slices TASK:ALGO,... (default: all 12)")
    args = ap.parse_args()
    slices = [tuple(s.split(":")) for s in args.only.split(",")] if args.only else SLICES
    torch.set_flush_denormal(True)
    print(f"CPU: {cpu_model()}; each run on 1 thread, as the table's grid runs them")
    torch.set_num_threads(1)
    squares = {n: (torch.randn(n, n), torch.randn(n, n)) for n in (256, 512, 1024, 2048)}
    t = least_ms({n: lambda a=a, b=b: a @ b for n, (a, b) in squares.items()}, args.rounds)
    rates = {n: 2 * n**3 / ms / 1e6 for n, ms in t.items()}  # GFLOP/s
    print("square products on 1 thread: " + ", ".join(f"{n}: {r:.0f}" for n, r in rates.items()))
    peak = max(rates.values())
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for task, algo in slices:
            for arm in (algo, f"{algo}+safety"):
                runs = published(task, arm)
                if not runs:
                    print(f"{task} {arm}: no published runs, left out")
                    continue
                per = measure(task, arm, args.rounds, Path(tmp))
                steps = pd.DataFrame([phase_steps(r) for r in runs]).sum()
                explore, task_updates = steps.explore_updates, steps.task_updates
                warmup = steps.env_steps - explore - task_updates  # steps without an update
                sim_s = steps.env_steps * per["sim_ms"] / 1e3
                floor_s = (
                    sim_s
                    + (
                        explore * per["explore_products_ms"]
                        + task_updates * per["task_products_ms"]
                    )
                    / 1e3
                )
                gflop = explore * per["explore_gflop"] + task_updates * per["task_gflop"]
                here_s = (
                    warmup * per["sim_ms"]
                    + explore * per["explore_step_ms"]
                    + task_updates * per["task_step_ms"]
                ) / 1e3
                rows.append({"task": task, "algo": algo, "arm": arm, **per, "sim_s": sim_s,
                             "gflop": gflop, "floor_s": floor_s, "steps_here_s": here_s,
                             "logged_s": steps.wall_s})  # fmt: skip
                step = (per["explore_step_ms"], per["task_step_ms"])
                floor = (per["sim_ms"] + per[f"{p}_products_ms"] for p in ("explore", "task"))
                print(
                    f"{task:9s}{arm:13s} step {step[0]:6.2f}/{step[1]:6.2f} ms, floor "
                    "{:6.2f}/{:6.2f} ms (explore/task); ".format(*floor)
                    + f"{int(steps.env_steps):7d} steps: {gflop / 1e3:6.1f} TFLOP; floor "
                    f"{floor_s / 60:5.1f} min, steps here {here_s / 60:5.1f} min, logged "
                    f"{steps.wall_s / 60:5.1f} min (one worker)"
                )
    table = pd.DataFrame(rows)
    # the best rate any product reached (the squares', or a module's own if it ran faster)
    for phase in ("explore", "task"):
        rate = table[f"{phase}_gflop"] / table[f"{phase}_products_ms"] * 1e3
        peak = max(peak, float(rate.max()))
    table["peak_s"] = table.sim_s + table.gflop / peak  # every product at that rate
    print(f"\nthe peak rate: {peak:.0f} GFLOP/s on 1 thread (at it, what packing or fusing the "
          "products could reach at best)")  # fmt: skip
    by_slice = table.groupby(["task", "algo"], sort=False)[
        ["peak_s", "floor_s", "steps_here_s", "logged_s"]
    ].sum() / (2 * 60)
    print("\nper slice on 2 workers (minutes; half the arms' sums: perfectly balanced workers)")
    print(by_slice.round(1).to_string())
    total = by_slice.sum()
    print(
        f"\nthe table on 2 workers: floor {total.floor_s / 60:.2f} h (every product at the peak "
        f"rate: {total.peak_s / 60:.2f} h), its steps at this code's "
        f"speed here {total.steps_here_s / 60:.2f} h, as logged by its runs "
        f"{total.logged_s / 60:.2f} h (on the CPUs that ran them)"
    )


if __name__ == "__main__":
    main()
