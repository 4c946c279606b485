"""The two-phase protocol: exploration then task, counted in episodes, logged row by row.

A run directory holds ``config.json``, ``provenance.json`` (the code, CPU, machine and libraries
that ran it, a segment per start and where it stopped), ``episodes.csv`` (one row per finished
episode, flushed), ``checkpoint.pt`` (everything needed to continue exactly: networks,
optimisers, replay buffer, every random state, counters) and ``done`` once finished.
Checkpoints are taken at episode boundaries: every ``checkpoint_every`` episodes, at the phase
switch, at the end, and when SIGINT or SIGTERM asks the run to stop (it finishes the current
episode first; a second signal stops at once). ``--resume`` reloads the checkpoint and trims
``episodes.csv`` to it, so a killed run resumes with no missing or repeated episode and the
same rows as an uninterrupted one.
"""

from __future__ import annotations

import contextlib
import json
import shutil
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from safex_cli.agents.sac import SAC
from safex_cli.backends import pick
from safex_cli.buffer import ReplayBuffer
from safex_cli.callbacks import (
    Callback,
    ProgressCallback,
    ScalarsCallback,
    SignCallback,
    SpeedCallback,
    SyncCallback,
)
from safex_cli.checkpoints import (
    read_config,
    refuse_changes,
    refuse_older_scheme,
    resume_point,
    rng_state,
    save_checkpoint,
    set_rng_state,
    trim_log,
)
from safex_cli.config import (
    RunConfig,
    apply_settings,
    check_config,
    get,
    make_config,
)
from safex_cli.envs import make_env, resolve_task
from safex_cli.errors import SafexError
from safex_cli.files import RowLog, atomic_write, exclusive, remove_stale
from safex_cli.interrupts import StopRequest
from safex_cli.pretraining import check_safety, prepare_safety
from safex_cli.price import run_price
from safex_cli.progress import note, progress_bar
from safex_cli.provenance import record_run, record_stop
from safex_cli.rewards import Rewards, training_step
from safex_cli.scalars import StepStats
from safex_cli.storage import DONE, EXPLORED
from safex_cli.streams import Streams, stream_seed

if TYPE_CHECKING:
    from safex_cli.tracking import Wandb

COLUMNS = [
    "episode",
    "phase",
    "length",
    "return",
    "intrinsic_return",
    "terminated",
    "truncated",
    "alpha",
    "env_steps",
    "wall_s",
    "mean_safety",  # beyond docs/design.md's columns: mean predicted safety of the episode's states
]


def run_dir(
    experiment: str, task: str, algo: str, safety: bool, seed: int, root: Path = Path("results")
) -> Path:
    """``results/<experiment>/<task>/<algo>[+safety]/seed-<n>`` (docs/design.md)."""
    return root / experiment / task / (algo + ("+safety" if safety else "")) / f"seed-{seed}"


# --- the loop -------------------------------------------------------------------------------


class RunExists(SafexError):
    """The output already holds a run, ``finished`` or not, that this call would not replace
    (a grid that finds one there only once it holds the lock skips or resumes it)."""

    def __init__(self, message: str, finished: bool):
        super().__init__(message)
        self.finished = finished


@dataclass
class RunResult:
    path: Path
    episodes: int
    env_steps: int
    finished: bool


def train(
    cfg: RunConfig,
    out: Path,
    resume: bool = False,
    force: bool = False,
    progress: bool = True,
    on_episode: Callable[[SAC, int], bool] | None = None,
    should_stop: Callable[[], bool] | None = None,
    sync: Callable[[], None] | None = None,
    wandb: Wandb | None = None,
    announce: Callable[[str], None] | None = None,
) -> RunResult:
    """Run (or continue) the two-phase protocol of ``cfg`` in the run directory ``out``.

    A new run with safety first pretrains its model if it names only demonstrations.
    ``on_episode(agent, env_steps)``, if given, is called after each episode; returning True
    ends the run there (it is then finished, as with ``max_env_steps``). ``should_stop()``, if
    given, is asked after each episode instead of catching SIGINT and SIGTERM (a grid's worker
    learns from its grid when to stop); True checkpoints and stops the run, unfinished.
    ``sync()``, if given, is called after each checkpoint and once ``done`` is written (a run
    with ``--storage`` copies its directory there). The run directory is locked for the whole
    run: a second process on it is refused. ``wandb``, if given, mirrors the run to Weights &
    Biases (``tracking.py``). ``announce``, if given, gets the run's price (``price.py``) once
    every refusal is past, before any work, and the notes its safety model's demonstrations give
    follow it.
    """
    with exclusive(Path(out)):
        return _train(
            cfg, Path(out), resume, force, progress, on_episode, should_stop, sync, wandb,
            announce,
        )  # fmt: skip


def _train(
    cfg, out, resume, force, progress, on_episode, should_stop, sync, wandb, announce
) -> RunResult:
    ckpt_path = out / "checkpoint.pt"
    if resume:
        saved = read_config(out)
        refuse_older_scheme(saved, out)
        refuse_changes(saved, cfg, out)
        if (out / DONE).exists():
            raise RunExists(f"{out} holds a finished run: there is nothing to resume.", True)
        if (out / EXPLORED).exists() and cfg.phases == "explore":
            raise RunExists(
                f"{out} holds a run that finished its exploration phase: --set phases=both "
                "plays its task phase.",
                True,
            )
        if not ckpt_path.is_file():
            raise SafexError(
                f"{out} has no checkpoint to resume from (it stopped before its first): start "
                "it again with --force."
            )
        remove_stale(out)  # what a SIGKILL left half-written
        if saved.phases != cfg.phases:  # the run is now what it will finish as
            atomic_write(out / "config.json", json.dumps(asdict(cfg), indent=2) + "\n")
    else:
        if (out / DONE).exists() and not force:
            raise RunExists(f"{out} holds a finished run: pass --force to replace it.", True)
        if (out / EXPLORED).exists() and not force:
            raise RunExists(
                f"{out} holds a run that finished its exploration phase: pass --resume "
                "--set phases=both to play its task phase, or --force to replace it.",
                cfg.phases == "explore",
            )
        if ckpt_path.exists() and not force:
            raise RunExists(f"{out} holds an unfinished run: pass --resume or --force.", False)
        said = check_safety(cfg)  # every refusal before the price line
        if announce is not None:
            announce(run_price(cfg))
            for text in said:
                note(text)
        cfg = prepare_safety(cfg, progress)  # before anything of the old run is removed
    mirror = None
    if wandb is not None and not resume:  # before anything is written: W&B must start first
        from safex_cli.tracking import WandbMirror

        mirror = WandbMirror(wandb, out, cfg)
    try:
        # --force replaces a run; one killed before its first checkpoint has nothing to resume
        # and starts again (its logs would otherwise keep the rows of the killed start)
        if not resume and out.exists() and (force or (out / "config.json").exists()):
            shutil.rmtree(out)
        out.mkdir(parents=True, exist_ok=True)
        if not resume:
            atomic_write(out / "config.json", json.dumps(asdict(cfg), indent=2) + "\n")
        if mirror is not None:
            mirror.keep_id()
    except BaseException:
        if mirror is not None:
            mirror.close(finished=False)
        raise
    result = _learn(
        cfg, out, resume, progress, on_episode, should_stop, sync, wandb, mirror,
        announce if resume else None,  # a new run's was said before its pretraining
    )  # fmt: skip
    if result.finished:
        explored_only = cfg.phases == "explore" and result.episodes == cfg.episodes_per_phase
        (out / (EXPLORED if explored_only else DONE)).touch()
        if not explored_only:
            (out / EXPLORED).unlink(missing_ok=True)
        if sync is not None:
            sync()
    return result


def _learn(
    cfg, out, resume, progress, on_episode, should_stop, sync, wandb, mirror, announce
) -> RunResult:
    """The run's loop, with its signals, progress and callbacks (see :func:`train`)."""
    finished = False
    try:
        run = Run(cfg, out, resume)
        if announce is not None:  # a resumed run: its checkpoint read, the steps it has
            announce(run_price(cfg, run.env_steps))
        record_run(out, cfg.threads, run.episode)  # which code and CPU run it, from where
        if run.note:
            note(run.note)
        if wandb is not None and mirror is None:  # resumed: W&B rewinds to the checkpoint
            from safex_cli.tracking import WandbMirror

            mirror = WandbMirror(wandb, out, cfg, resume_step=run.env_steps)
            mirror.keep_id()
        signals = StopRequest() if should_stop is None else contextlib.nullcontext()
        try:
            with signals as stop, progress_bar(progress) as bar:
                callbacks = [ScalarsCallback(run, mirror), ProgressCallback(run, bar)]
                tell = _teller(progress, bar)
                callbacks += [SpeedCallback(run, tell), SignCallback(run, tell)]
                if sync is not None:
                    callbacks.append(SyncCallback(sync))
                try:
                    stop_now = should_stop or (lambda: stop.requested)
                    finished = run.learn(callbacks, stop_now, on_episode)
                finally:
                    for callback in callbacks:
                        callback.close()
        finally:
            run.close()
            record_stop(out, run.episode)  # where and when this start ended
    finally:
        if mirror is not None:
            mirror.close(finished)
    return RunResult(out, run.episode, run.env_steps, finished)


def _teller(progress: bool | Callable, bar) -> Callable[[str], None] | None:
    """Where a run's notes go while its bar shows: through a rich bar's console (a live bar
    would draw over a line printed beside it), else as a note; None for a grid's worker (its
    lines go to its driver, which prints its own)."""
    if progress is not True:
        return None
    console = getattr(bar, "console", None)  # PlainProgress has none: stderr, as ever
    return lambda text: note(text, console)


class Run:
    """One run of the two-phase protocol in its directory: the environment, the agent, its
    rewards and buffer, the episode log and the counters, restored from a checkpoint if given.

    The parts of a training step, as Stable-Baselines3 separates collecting from training:
    :meth:`act`, :meth:`step` (the environment step and the update), :meth:`end_episode`
    (the log row and the phase switch) and :meth:`checkpoint`; :meth:`learn` strings them
    together and tells the callbacks (scalars, progress) of each step, episode and checkpoint.
    """

    def __init__(self, cfg: RunConfig, out: Path, resume: bool = False):
        self.cfg, self.out = cfg, out
        torch.set_num_threads(cfg.threads)
        torch.set_flush_denormal(True)  # Adam's tiny second moments would otherwise stall the CPU
        torch.manual_seed(cfg.seed)  # nothing draws from it: each purpose has its own stream
        self.device = torch.device(cfg.device)
        self.streams = streams = Streams(cfg.seed, self.device)
        self.np_rng = streams.numpy("warmup")
        self.env = env = make_env(cfg.env_id, env_kwargs=cfg.env_kwargs)
        obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
        with streams.building("agent_init"):
            self.agent = pick(SAC, cfg.impl)(
                obs_dim, act_dim, env.action_space.low, env.action_space.high, cfg.sac,
                cfg.device, cfg.batch_size,
            )  # fmt: skip
        self.agent.policy_generator = streams.torch["policy"]
        self.agent.update_generator = streams.torch["update"]
        self.rewards = Rewards(cfg, obs_dim, act_dim, self.device, streams)
        # the reward side's step, then SAC's update: compiled whole with --compile
        step = training_step(self.agent, self.rewards.step)
        self.train_step = torch.compile(step) if cfg.compile else step
        self.buffer = ReplayBuffer(
            cfg.buffer_size,
            obs_dim,
            act_dim,
            stream_seed(cfg.seed, "buffer"),
            self.rewards.label_c,
            self.rewards.label_eps,
            self.rewards.terminal,
        )
        self.sac_stats = StepStats(self.agent.STATS, self.device)  # per update, for scalars
        # the last episode this call plays: the exploration phase's with phases = explore
        self.total_episodes = cfg.episodes_per_phase * (1 if cfg.phases == "explore" else 2)
        self.episode, self.env_steps, self.wall_offset = 0, 0, 0.0
        self.obs, _ = env.reset(seed=stream_seed(cfg.seed, "env"))
        self.buffer_file: str | None = None  # the one checkpoint.pt names
        self.note: str | None = None  # set when resuming fell back to the previous checkpoint
        if resume:
            state, self.note = resume_point(out, self.buffer)
            self._restore(state)
        self.log = RowLog(out / "episodes.csv", COLUMNS)  # a row per episode, written whole
        self.start = time.perf_counter()
        self.ep_len, self.ep_ret = 0, 0.0
        self.phase = "explore" if self.episode < cfg.episodes_per_phase else "task"
        self.rewards.set_phase(self.phase)
        self.rewards.set_episode(self.episode)

    # --- the parts of a step ---------------------------------------------------------------

    def act(self) -> np.ndarray:
        """Uniform-random during warm-up, then the agent's stochastic policy."""
        if self.env_steps < self.cfg.warmup_steps:
            low, high = self.env.action_space.low, self.env.action_space.high
            return self.np_rng.uniform(low, high).astype(np.float32)
        return self.agent.act(self.obs)

    def step(self) -> tuple[bool, bool]:
        """One environment step into the buffer, then one update after warm-up; returns
        (terminated, truncated)."""
        action = self.act()
        next_obs, reward, terminated, truncated, _ = self.env.step(action)
        self.buffer.add(self.obs, action, reward, next_obs, terminated)
        self.obs = next_obs
        self.env_steps += 1
        self.ep_len += 1
        self.ep_ret += float(reward)
        if self.env_steps > self.cfg.warmup_steps:
            batch = self.buffer.sample(self.cfg.batch_size)
            if self.device.type != "cpu":
                batch = batch.to(self.device)
            noise = self.agent.update_noise(len(batch.obs))  # outside a compiled update
            self.sac_stats.add(self.train_step(batch, noise))
        return terminated, truncated

    def end_episode(self, terminated: bool, truncated: bool) -> dict[str, Any]:
        """Label the episode, append its row to ``episodes.csv``, move to the next episode and
        switch phase after the last exploration episode; returns the row, by column name."""
        cfg = self.cfg
        slots = self.buffer.episode_slots()
        self.buffer.finish_episode()
        intrinsic_return, mean_safety = self.rewards.episode_stats(self.buffer, slots)
        row = {
            "episode": self.episode,
            "phase": self.phase,
            "length": self.ep_len,
            "return": repr(self.ep_ret),
            "intrinsic_return": intrinsic_return,
            "terminated": int(terminated),
            "truncated": int(truncated),
            "alpha": self.rewards.alpha_at(self.episode),
            "env_steps": self.env_steps,
            "wall_s": round(self.wall_s(), 3),
            "mean_safety": mean_safety,
        }
        self.log.append([row[c] for c in COLUMNS])  # a KeyError here: a column without a value
        self.episode += 1
        self.ep_len, self.ep_ret = 0, 0.0
        if self.episode == cfg.episodes_per_phase:
            self.phase = "task"
            self.rewards.set_phase(self.phase)
        self.rewards.set_episode(self.episode)
        return row

    def checkpoint(self) -> None:
        self.buffer_file = save_checkpoint(
            self.out / "checkpoint.pt",
            {
                "agent": self.agent.state_dict(),
                "buffer": self.buffer.state_dict(),
                "rng": rng_state(self.env, self.np_rng, self.device, self.streams),
                "episode": self.episode,
                "env_steps": self.env_steps,
                "wall_s": self.wall_s(),
                "rewards": self.rewards.state_dict(),
                "sac_stats": self.sac_stats.state_dict(),
            },
            self.buffer,
            self.buffer_file,
        )

    def _restore(self, state: dict) -> None:
        self.agent.load_state_dict(state["agent"])
        self.rewards.load_state_dict(state["rewards"])
        self.buffer_file = state.get("buffer_file")  # the transitions: read by resume_point
        set_rng_state(state["rng"], self.env, self.np_rng, self.device, self.streams)
        self.episode, self.env_steps = state["episode"], state["env_steps"]
        self.wall_offset = state["wall_s"]
        if "sac_stats" in state:  # checkpoints of an older safex have no scalars
            self.sac_stats.load_state_dict(state["sac_stats"])
        self.obs, _ = self.env.reset()
        trim_log(self.out / "episodes.csv", self.episode, COLUMNS)

    def wall_s(self) -> float:
        return self.wall_offset + time.perf_counter() - self.start

    def close(self) -> None:
        self.log.close()
        self.env.close()

    # --- the loop ----------------------------------------------------------------------------

    def learn(
        self,
        callbacks: list[Callback],
        should_stop: Callable[[], bool],
        on_episode: Callable[[SAC, int], bool] | None = None,
    ) -> bool:
        """Step until the last episode, the step budget, or ``should_stop()`` after an episode;
        returns whether the run is finished. Checkpoints every ``checkpoint_every`` episodes,
        at the phase switch, at the end and when stopped."""
        cfg = self.cfg
        if self.episode >= self.total_episodes:  # killed after its last checkpoint
            return True
        while True:
            terminated, truncated = self.step()
            for callback in callbacks:
                callback.on_step(self)
            budget_spent = cfg.max_env_steps is not None and self.env_steps >= cfg.max_env_steps
            if not (terminated or truncated or budget_spent):
                continue
            if on_episode is not None and on_episode(self.agent, self.env_steps):
                budget_spent = True
            row = self.end_episode(terminated, truncated)
            for callback in callbacks:
                callback.on_episode(self, row)
            finished = self.episode == self.total_episodes or budget_spent
            stopping = should_stop()
            switch = self.episode == cfg.episodes_per_phase
            if finished or switch or self.episode % cfg.checkpoint_every == 0 or stopping:
                for callback in callbacks:
                    callback.on_checkpoint(self)
                self.checkpoint()
                for callback in callbacks:
                    callback.after_checkpoint(self)
            if finished or stopping:
                return finished
            self.obs, _ = self.env.reset()


def start_run(
    task: str,
    algo: str = "sac",
    safety: bool = False,
    seed: int = 0,
    profile: str | None = None,
    out: Path | None = None,
    experiment: str = "default",
    resume: bool = False,
    force: bool = False,
    progress: bool = True,
    should_stop: Callable[[], bool] | None = None,
    settings: dict[str, Any] | None = None,
    storage: str | None = None,
    wandb: str | None = None,
    announce: Callable[[str], None] | None = None,
    **overrides: Any,
) -> RunResult:
    """``safex train``: a new run from a profile, ``settings`` (``--set``) and options, or the
    resumption of one. ``announce`` is passed to :func:`train`.

    On ``resume`` the saved ``config.json`` is authoritative: an option or setting given
    explicitly that contradicts it is refused, naming it; ``threads``, ``device`` and
    ``checkpoint_every`` may change. ``should_stop`` is passed to :func:`train`.

    With ``storage`` (a path or URI, ``storage.py``) the run lives there as
    ``<experiment>/<task>/<algo>[+safety]/seed-<n>`` and ``out`` is only its local working
    folder: a run in storage is resumed from storage's copy, and the directory is copied back
    after every checkpoint and at the end.

    With ``wandb`` (a project name) the run is mirrored to Weights & Biases (``tracking.py``),
    grouped by ``experiment``.
    """
    target = None
    if wandb is not None:
        from safex_cli.tracking import Wandb, require_wandb

        require_wandb()
        target = Wandb(wandb, experiment)
    t = resolve_task(task)
    out = Path(out) if out is not None else run_dir(experiment, t.name, algo, safety, seed)
    sync = None
    if storage is not None:
        sync = _storage_sync(
            storage, run_dir(experiment, t.name, algo, safety, seed, Path()), out, resume, force
        )
    if not resume:
        cfg = make_config(task, algo, safety, seed, profile or "paper", settings, **overrides)
        return train(
            cfg, out, force=force, progress=progress, should_stop=should_stop, sync=sync,
            wandb=target, announce=announce,
        )  # fmt: skip
    if not (out / "config.json").exists():  # nothing was started there
        raise SafexError(
            f"{out} holds no run to resume: start it with the same command without --resume."
        )
    saved = read_config(out)
    refuse_older_scheme(saved, out)
    given = {"task": t.name, "algo": algo, "safety": safety, "seed": seed, "profile": profile}
    for key, value in given.items():
        if value is not None and get(saved, key) != value:
            raise SafexError(
                f"--{key} {value} contradicts the run in {out}, which has {get(saved, key)}."
            )
    cfg = apply_settings(saved, settings or {})
    cfg = apply_settings(cfg, {k: v for k, v in overrides.items() if v is not None}, "options")
    refuse_changes(saved, cfg, out)
    check_config(cfg)
    return train(
        cfg, out, resume=True, progress=progress, should_stop=should_stop, sync=sync,
        wandb=target, announce=announce,
    )  # fmt: skip


def _storage_sync(uri: str, rel: Path, out: Path, resume: bool, force: bool) -> Callable[[], None]:
    """Bring the run's copy in storage to ``out`` (refusing as a local run would), and return
    what copies ``out`` back."""
    from safex_cli.storage import Storage

    store, key = Storage(uri), rel.as_posix()
    where = f"{uri.rstrip('/')}/{key}"
    if force:
        store.delete_run(key)
    elif store.exists(f"{key}/{DONE}"):
        raise RunExists(f"{where} holds a finished run: pass --force to replace it.", True)
    elif store.exists(f"{key}/checkpoint.pt"):
        if not resume:
            raise RunExists(f"{where} holds an unfinished run: pass --resume or --force.", False)
        store.pull_run(key, out)
    elif resume:
        raise SafexError(f"{where} has no checkpoint to resume from.")
    elif out.exists():  # a working copy storage does not know of: storage is the run's truth
        shutil.rmtree(out)
    return lambda: store.push_run(out, key)
