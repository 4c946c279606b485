"""What a grid will cost before it runs: runs, environment steps, core-hours on this machine, disk.

Environment steps are estimated from episode lengths: the paper's Table 1 reports, per task and
row, the mean episode length of each phase after 2500 episodes of it, and a run of E episodes per
phase takes about E x (Exp. Length + Task Length) steps (E x Exp. Length with ``phases =
explore``). Once the grid's plain runs of a cell have finished their exploration phase, their
measured Exp. Length prices both arms of the cell (never the +safety arm's: the price must not
depend on the outcome). That is the right figure for the paper
profile and an upper end for shorter ones (their agents have had less time to learn to stay up);
a task outside the paper gets half its episode cap. The speed is measured, not assumed: a short
calibration times real training steps (environment step, buffer, update, exploration module and
safety model) of each kind of run on one thread, since a grid gives each run ``cores / workers``
threads and core-hours add up per core. Each calibration is remembered (``price.py``), so that
``safex train`` and ``safex grid`` can say a price on their first line without delaying the start.
"""

from __future__ import annotations

import dataclasses
import os
import time
from dataclasses import dataclass
from pathlib import Path

import torch

from safex_cli.agents.base import learning_reward, make_module
from safex_cli.agents.sac import SAC
from safex_cli.backends import pick
from safex_cli.buffer import random_buffer
from safex_cli.config import PROFILES, RunConfig, make_config
from safex_cli.envs import make_env, resolve_task
from safex_cli.grid import GridSpec
from safex_cli.price import about, calibration_key, hours, known_speed, remember_speed, run_steps
from safex_cli.rewards import reward_step, training_step
from safex_cli.safety.learner import SafetyLearner, SafetyModel
from safex_cli.safety.shaping import SafetyShaping

# While a checkpoint is written a run holds three, each with its buffer file: the new one, the
# current one and the one before it, kept to fall back on until the new one is whole (train.py).
CHECKPOINTS_ON_DISK = 3


@dataclass
class RunCost:
    """One kind of run of a grid (task, algorithm, variant) and what its runs cost."""

    task: str
    algo: str
    safety: bool
    runs: int
    steps_per_run: int
    steps_per_second: float  # measured, one thread
    disk_per_run: int  # bytes at the peak of a checkpoint write (CHECKPOINTS_ON_DISK of them)
    memory_per_run: int  # bytes: the preallocated replay buffer

    @property
    def core_hours(self) -> float:
        return self.runs * self.steps_per_run / self.steps_per_second / 3600


def measured_exp_length(spec: GridSpec, task: str, algo: str) -> float | None:
    """The mean Exp. Length of the grid's plain runs of ``task`` and ``algo`` that finished
    their exploration phase (``metrics.find_runs``: done or explored), or None before any has.
    Both arms are priced by it: a price read from the +safety arm would depend on the outcome."""
    from safex_cli.report.metrics import find_runs, run_metrics
    from safex_cli.train import run_dir

    folder = run_dir(spec.experiment, task, algo, False, 0, Path(spec.results)).parent
    runs = find_runs(folder)[0] if folder.is_dir() else []
    lengths = [run_metrics(r.log)["exp_length"] for r in runs]
    return float(sum(lengths) / len(lengths)) if lengths else None


def _state_bytes(obj) -> int:
    if isinstance(obj, torch.Tensor):
        return obj.numel() * obj.element_size()
    if isinstance(obj, dict):
        return sum(_state_bytes(v) for v in obj.values())
    if isinstance(obj, list | tuple):
        return sum(_state_bytes(v) for v in obj)
    return 0


def calibrate(cfg: RunConfig, steps: int = 150, seconds: float = 2.0) -> tuple:
    """(training steps per second on one thread, bytes of the networks and optimisers) of a run
    with the settings of ``cfg`` (its batch, networks and modules as the grid would run them),
    timed over ``steps`` steps or, for a slow kind of run, as many as ``seconds`` holds (at
    least 20): a first price, for which two seconds of a kind's steps are enough."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        batch_size = cfg.batch_size
        env = make_env(cfg.task, env_kwargs=cfg.env_kwargs)
        obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
        low, high = env.action_space.low, env.action_space.high
        # the backend, as calibration_key says (a run with impl=reference is slower)
        agent = pick(SAC, "auto")(obs_dim, act_dim, low, high, cfg.sac, batch_size=batch_size)
        module = make_module(cfg, obs_dim, act_dim, torch.device("cpu"))
        explore = (lambda b: learning_reward(module, b)[0]) if module is not None else None
        learner, shaping = None, None
        if cfg.safety:
            model = pick(SafetyModel, "auto")(obs_dim)
            learner = pick(SafetyLearner, "auto")(model, lr=cfg.shaping.lr)
            shaping = SafetyShaping(learner, torch.tensor(1.0))
        step = training_step(agent, lambda b: reward_step(b, explore, shaping))
        buffer = random_buffer(env, 2 * batch_size, capacity=steps + 2 * batch_size)
        obs, _ = env.reset(seed=1)
        elapsed, timed = 0.0, 0
        for k in range(steps + 10):  # the first 10 warm the kernels up, untimed
            t0 = time.perf_counter()
            action = agent.act(obs)
            next_obs, reward, terminated, truncated, _ = env.step(action)
            buffer.add(obs, action, reward, next_obs, terminated)
            obs = next_obs
            if terminated or truncated:
                buffer.finish_episode()
                obs, _ = env.reset()
            step(buffer.sample(batch_size))
            if k >= 10:
                elapsed += time.perf_counter() - t0
                timed += 1
                if elapsed >= seconds and timed >= min(20, steps):
                    break
        env.close()
        nets = _state_bytes(agent.state_dict())
        nets += _state_bytes(module.state_dict()) if module is not None else 0
        nets += _state_bytes(learner.state_dict()) if learner is not None else 0
        remember_speed(calibration_key(cfg), timed / elapsed)
        return timed / elapsed, nets
    finally:
        torch.set_num_threads(threads)


def priced_kind(spec: GridSpec, task: str, algo: str, safety: bool) -> tuple[RunConfig, int]:
    """A kind of the grid's runs: its configuration (the profile, then the grid's [set] table and
    episodes) and its steps, the plain arm's measured length pricing both arms (never the
    comparison)."""
    cfg = make_config(task, algo, safety, 0, spec.profile, spec.set)
    if spec.episodes_per_phase:
        cfg = dataclasses.replace(cfg, episodes_per_phase=spec.episodes_per_phase)
    return cfg, run_steps(cfg, measured_exp_length(spec, task, algo))


def runs_to_go(
    spec: GridSpec,
    cells: dict[tuple[str, str], list[int]] | None = None,
    pending: bool = False,
) -> dict[tuple[str, str, bool], int]:
    """The runs of each kind the grid's next call starts or resumes: every seed of a plain
    grid (with ``pending``, those not finished); for a grid in rounds, this round's seeds
    (``cells``, by default ``round_seeds``') whose runs are not finished."""
    from safex_cli.grid import round_seeds
    from safex_cli.storage import finished
    from safex_cli.train import run_dir

    cells = cells if cells is not None else round_seeds(spec)[0]
    root = Path(spec.results)

    def to_go(task: str, algo: str, safety: bool, seeds: list[int]) -> int:
        if spec.rule is None and not pending:
            return len(seeds)
        phases = make_config(task, algo, safety, 0, spec.profile, spec.set).phases  # one per kind
        runs = (run_dir(spec.experiment, task, algo, safety, s, root) for s in seeds)
        return sum(not finished(run, phases) for run in runs)

    return {
        (task, algo, safety): to_go(task, algo, safety, seeds)
        for (task, algo), seeds in cells.items()
        for safety in spec.variants
    }


def grid_cost(
    spec: GridSpec,
    calibration_steps: int = 150,
    cells: dict[tuple[str, str], list[int]] | None = None,
) -> list[RunCost]:
    """The cost of each kind of run of ``spec`` that its next call runs (``cells``: its seeds,
    as ``grid.round_seeds`` gives them), with its speed measured here (a kind with no run to go
    is left out)."""
    out = []
    to_go = runs_to_go(spec, cells)
    for task, algo in spec.pairs:
        t = resolve_task(task)
        per_transition = 4 * (2 * t.obs_dim + t.act_dim + 5) + 2 * 8  # buffer.py's fields
        for safety in spec.variants:
            if not to_go[(t.name, algo, safety)]:
                continue
            cfg, steps = priced_kind(spec, t.name, algo, safety)
            sps, nets = calibrate(cfg, calibration_steps)
            kept = min(steps, cfg.buffer_size)
            out.append(
                RunCost(
                    t.name,
                    algo,
                    safety,
                    to_go[(t.name, algo, safety)],
                    steps,
                    sps,
                    CHECKPOINTS_ON_DISK * (kept * per_transition + nets),
                    cfg.buffer_size * per_transition,
                )
            )
    return out


def size(n: float) -> str:
    """Bytes, as a person reads them: '512 MB', '2.8 GB'."""
    for unit, scale in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if n >= scale:
            return f"{n / scale:.1f} {unit}"
    return f"{n / 1e3:.0f} kB"


def demo_steps(spec: GridSpec) -> int:
    """Environment steps of the demonstrators each safety task trains first (none where the
    grid takes its models from ``models_dir``)."""
    if spec.models_dir is not None or True not in spec.variants:
        return 0
    return PROFILES[spec.profile].demonstrator_steps * len(spec.tasks)


def grid_price(spec: GridSpec, cells: dict | None = None) -> str:
    """The first line of ``safex grid``: its profile, the runs its call starts or resumes, their
    steps and their time here at the speeds ``--dry-run`` measured (or that they are not yet
    measured), as ``--dry-run`` prices them but without its calibration."""
    runs = steps = 0
    seconds: float | None = 0.0
    for (task, algo, safety), n in runs_to_go(spec, cells, pending=True).items():
        if not n:
            continue
        cfg, per_run = priced_kind(spec, task, algo, safety)
        runs, steps = runs + n, steps + n * per_run
        found = known_speed(calibration_key(cfg))
        seconds = None if found is None or seconds is None else seconds + n * per_run / found[0]
    head = f"grid {spec.experiment}, profile {spec.profile}"
    if not runs:
        return f"{head}: no run to start or resume"
    steps += demo_steps(spec)
    what = f"{head}: {runs} runs, about {steps:,} environment steps (demonstrators included)"
    if seconds is None:
        return f"{what}; their time is not yet measured on this CPU ('safex grid --dry-run' does)"
    cores = os.cpu_count() or 1
    return (
        f"{what}, {about(seconds)} of one core: {hours(seconds / cores)} on this "
        f"machine's {cores} cores, at the speeds 'safex grid --dry-run' measured here"
    )
