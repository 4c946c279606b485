"""The two-phase protocol: exploration then task, counted in episodes, logged row by row.

A run directory holds ``config.json``, ``provenance.json`` (the code, CPU and libraries that
ran it, a segment per resumption that changed them), ``episodes.csv`` (one row per finished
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
import dataclasses
import json
import os
import shutil
import signal
import time
import zipfile
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from safex_cli.agents.base import learning_reward, make_module
from safex_cli.agents.reference import ReferenceSAC, ReferenceSafetyLearner
from safex_cli.agents.sac import SAC, extrinsic
from safex_cli.buffer import Batch, ReplayBuffer
from safex_cli.config import (
    RNG_SCHEME,
    RunConfig,
    apply_settings,
    changed_settings,
    check_config,
    config_from_dict,
    get,
    make_config,
)
from safex_cli.demos.store import read_attrs
from safex_cli.envs import env_kwargs_text, make_env, resolve_task
from safex_cli.errors import SafexError
from safex_cli.files import RowLog, atomic_write, exclusive, remove_stale, replacing, write_rows
from safex_cli.progress import note, progress_bar
from safex_cli.provenance import record_run
from safex_cli.safety.labels import DEFAULT_EPS, default_c
from safex_cli.safety.model import INPUT_NORM, SafetyLearner, load_safety_model, pretrain
from safex_cli.safety.shaping import SafetyShaping, alpha_at
from safex_cli.scalars import (
    SAC_SUMS,
    SAC_TAGS,
    SAFETY_TAGS,
    OwnStates,
    ScalarLog,
    StepStats,
    explore_row,
    explore_tags,
    sac_means,
    safety_row,
)
from safex_cli.streams import Streams, stream_seed

if TYPE_CHECKING:
    from safex_cli.tracking import Wandb, WandbMirror

EXPLORED = "explored"  # the marker of a run that played its exploration phase only (phases)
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


# --- files ----------------------------------------------------------------------------------


PREVIOUS = "checkpoint.prev.pt"  # the checkpoint before checkpoint.pt, kept to fall back on


def save_checkpoint(
    path: Path, state: dict, buffer: ReplayBuffer | None = None, current_buffer: str | None = None
) -> str | None:
    """Write ``checkpoint.pt`` and the buffer's transitions, keeping the checkpoint before it
    (``checkpoint.prev.pt``) and its buffer file (``current_buffer``, the one the present
    ``checkpoint.pt`` names); returns the new buffer file's name.

    In this order, so that a kill at any moment leaves a checkpoint whose buffer file exists,
    and from the second checkpoint on a previous one to fall back on:

    1. the transitions go to a new ``buffer-<token>.npz``, the file the checkpoint names;
    2. the checkpoint goes to ``checkpoint.pt.tmp``, flushed and read back;
    3. the current checkpoint becomes the previous one (a hard link: ``checkpoint.pt`` itself
       is never missing);
    4. the new checkpoint is renamed onto ``checkpoint.pt``;
    5. buffer files that neither checkpoint names are removed.

    A write that fails or is interrupted removes what it had not committed, the new buffer file
    too while the checkpoint naming it is not in place.
    """
    run = path.parent
    name = f"buffer-{os.urandom(6).hex()}.npz" if buffer is not None else None
    checkpoint = None
    try:
        if buffer is not None:
            with replacing(run / name) as w:
                buffer.save_data(w.tmp)
            state = {**state, "buffer_file": name}
        with replacing(path) as checkpoint:
            torch.save(state, checkpoint.tmp)
            load_checkpoint(checkpoint.tmp)  # complete and readable, or the old one stays
            if path.exists() and not _same_file(path, run / PREVIOUS):
                with replacing(run / PREVIOUS) as previous:
                    os.link(path, previous.tmp)
    except BaseException:
        if name is not None and not (checkpoint is not None and checkpoint.committed):
            (run / name).unlink(missing_ok=True)
        raise
    for old in run.glob("buffer-*.npz"):
        if old.name not in (name, current_buffer):
            old.unlink()
    return name


def _remove_orphans(run: Path, state: dict) -> None:
    """Remove the buffer files that neither checkpoint names (a SIGKILL between a buffer file
    and the checkpoint naming it leaves one)."""
    keep = {state.get("buffer_file")}
    if (run / PREVIOUS).is_file():
        with contextlib.suppress(SafexError, AttributeError):
            keep.add(load_checkpoint(run / PREVIOUS).get("buffer_file"))
    for old in run.glob("buffer-*.npz"):
        if old.name not in keep:
            old.unlink()


def _same_file(a: Path, b: Path) -> bool:
    """Whether ``b`` is already ``a`` (a save stopped after its hard link, before its rename)."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def load_checkpoint(path: Path) -> dict:
    """Read a checkpoint with ``weights_only=True``: tensors and plain containers, never pickle."""
    if not path.is_file():
        raise SafexError(f"{path.parent} has no checkpoint to resume from.")
    try:
        return torch.load(path, weights_only=True, map_location="cpu")
    except Exception as e:
        raise SafexError(f"{path} is damaged or truncated and cannot be loaded.") from e


def load_buffer(run: Path, state: dict, buffer: ReplayBuffer) -> None:
    path = run / state.get("buffer_file", "buffer.npz")
    try:
        buffer.load_data(path)
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as e:
        raise SafexError(f"{path} is missing, damaged or truncated.") from e


def resume_point(run: Path, buffer: ReplayBuffer) -> tuple[dict, str | None]:
    """The newest checkpoint of ``run`` that loads whole, its transitions read into
    ``buffer``; and, where the newest was damaged and the previous one is used, one sentence
    saying so. The previous one then becomes ``checkpoint.pt``, so that the next checkpoint
    keeps it as its fallback instead of the damaged file."""
    path = run / "checkpoint.pt"
    try:
        state = load_checkpoint(path)
        buffer.load_state_dict(state["buffer"])
        load_buffer(run, state, buffer)
        _remove_orphans(run, state)
        return state, None
    except SafexError as newest:
        if not (run / PREVIOUS).is_file():
            raise
        damaged = newest
    try:
        state = load_checkpoint(run / PREVIOUS)
        buffer.load_state_dict(state["buffer"])
        load_buffer(run, state, buffer)
    except SafexError:
        raise damaged from None
    os.replace(run / PREVIOUS, path)
    _remove_orphans(run, state)
    note = (
        f"{str(damaged).rstrip('.')}: resuming from the checkpoint before it, at episode "
        f"{state['episode']}."
    )
    return state, note


def read_config(run: Path) -> RunConfig:
    path = run / "config.json"
    try:
        return config_from_dict(json.loads(path.read_text()))
    except FileNotFoundError:
        raise SafexError(f"{run} has no config.json: it is not a run directory.") from None
    except (ValueError, TypeError, AttributeError) as e:
        raise SafexError(f"{path} is damaged and cannot be read.") from e


# the settings `safex train` has an option of its own for (the others are --set KEY=VALUE)
OPTIONS = (
    "demos", "safety_model", "episodes_per_phase", "warmup_steps", "batch_size", "buffer_size",
    "checkpoint_every", "max_env_steps", "log_every", "threads", "device", "compile",
)  # fmt: skip


def refuse_changes(saved: RunConfig, given: RunConfig, out: Path) -> None:
    """Refuse, naming the option or setting, a value given for a resumed run that its config
    contradicts (only threads, device and checkpoint_every may change)."""
    for key, old, new in changed_settings(saved, given):
        if key == "env_kwargs":
            what, old = f"env_kwargs {env_kwargs_text(new) or '(none)'}", env_kwargs_text(old)
            old = old or "the environment's defaults"
        elif "." in key or key not in OPTIONS:
            what = f"--set {key}={new}"
        else:
            what = f"--{key.replace('_', '-')} {new}"
        raise SafexError(f"{what} contradicts the run in {out}, which has {old}.")


def refuse_older_scheme(saved: RunConfig, out: Path) -> None:
    """A run of a safex that drew everything from one generator is not resumed by this one,
    which would continue it from per-purpose streams: the run would be neither."""
    if saved.rng != RNG_SCHEME:
        raise SafexError(
            f"{out} was made by an older safex that drew all its random numbers from one "
            "generator; this one draws them per purpose and cannot resume it without mixing "
            "the two: start it again with --force."
        )


def trim_log(path: Path, episodes: int) -> None:
    """Keep the first ``episodes`` rows (those the checkpoint knows about), under this safex's
    header (``files.write_rows``)."""
    # read as bytes: read_text would turn csv's \r\n into \n, and a resumed log would mix the two
    lines = path.read_bytes().decode().splitlines(keepends=True) if path.exists() else []
    write_rows(path, COLUMNS, lines[: episodes + 1])


# --- rewards: what the agent maximises in each phase ---------------------------------------


class Rewards:
    """The reward side of a run: the extrinsic reward, the exploration module of Proto or L2E
    and the safety transform, combined per phase; plus their per-episode statistics.
    """

    def __init__(
        self,
        cfg: RunConfig,
        obs_dim: int,
        act_dim: int,
        device: torch.device | str,
        streams: Streams | None = None,
    ):
        """``streams``: the run's (by default, the seed's own)."""
        streams = streams if streams is not None else Streams(cfg.seed, device)
        self.cfg = cfg
        self.alpha = torch.zeros((), device=device)
        with streams.building("explorer_init"):
            self.explorer = make_module(cfg, obs_dim, act_dim, device)
        if self.explorer is not None and hasattr(self.explorer, "generator"):
            self.explorer.generator = streams.torch["explorer"]
        self.explore_tags = explore_tags(self.explorer)
        self.explore_stats = StepStats(len(self.explore_tags), device)
        self._zero = torch.zeros((), device=device)  # a metric a step did not compute (bench/)
        self.batch = cfg.batch_size
        # Proto's queue pointer is Python state: keep the modules out of a compiled update.
        self._explore = None if self.explorer is None else torch.compiler.disable(self._learn)
        self.safety_stats = torch.zeros(2, device=device)  # summed by SafetyShaping
        self.own_states = OwnStates()  # the model on the agent's finished episodes
        self.safety: SafetyLearner | ReferenceSafetyLearner | None = None
        # the agent's own episodes are labelled on the scale of the safety model's labels
        self.label_c, self.label_eps = default_c(cfg.env_id), DEFAULT_EPS
        self.terminal = "zero"  # the reading of a terminated episode's final observation
        self.clip: tuple[float, float] | None = None  # shaping.clip: the labels' range
        if cfg.safety:
            with streams.building("safety_init"):  # its weights are then loaded
                model, saved = load_safety_model(Path(cfg.safety_model), cfg.env_id, obs_dim)
            learner = ReferenceSafetyLearner if cfg.impl == "reference" else SafetyLearner
            self.safety = learner(model.to(device), lr=cfg.shaping.lr)
            self.label_c = float(saved.get("safety_c", self.label_c))
            self.label_eps = float(saved.get("safety_eps", self.label_eps))
            self.terminal = str(saved.get("safety_terminal", "zero"))
            made_in = saved.get("env_kwargs", {})
            if made_in != cfg.env_kwargs:
                raise SafexError(
                    f"{cfg.safety_model} was pretrained on demonstrations of {cfg.env_id} with "
                    f"{env_kwargs_text(made_in) or 'its default arguments'}, not "
                    f"{env_kwargs_text(cfg.env_kwargs) or 'its default arguments'} as this run."
                )
            wanted = cfg.shaping.terminal_label
            if wanted not in ("model", self.terminal):
                raise SafexError(
                    f"--set shaping.terminal_label={wanted} contradicts {cfg.safety_model}, "
                    f"pretrained on final observations labelled '{self.terminal}': label the "
                    f"demonstrations with --terminal-label {wanted} and pretrain again."
                )
            if cfg.shaping.clip:
                if "label_range" not in saved:
                    raise SafexError(
                        f"{cfg.safety_model} keeps no range of its labels (an older safex "
                        "pretrained it): pretrain it again to use shaping.clip."
                    )
                self.clip = tuple(float(v) for v in saved["label_range"])

    def _learn(self, batch: Batch) -> torch.Tensor:
        """The module's training step and intrinsic reward, its statistics kept on the device."""
        r, metrics = learning_reward(self.explorer, batch)
        values = [metrics.get(name, self._zero) for name in self.explorer.metrics]
        self.explore_stats.add([r.sum(), torch.dot(r, r), *values])
        return r

    def scalars(self, updates: int) -> dict[str, float | str]:
        """The module's and the safety model's means since the last call (``updates``: the SAC
        updates since then, one safety call each)."""
        out: dict[str, float | str] = {}
        explore = self.explore_stats.take()
        if explore is not None:
            out.update(zip(self.explore_tags, explore_row(explore, self.batch), strict=True))
        if self.safety is not None and updates > 0:
            sums = self.safety_stats.tolist()
            self.safety_stats.zero_()
            row = safety_row(sums, updates, self.batch, self.cfg.shaping.learn)
            out.update(zip(SAFETY_TAGS[:2], row, strict=True))
        if self.safety is not None:
            out.update(zip(SAFETY_TAGS[2:], self.own_states.take(), strict=True))
        return out

    def reward_fn(self, phase: str) -> Callable[[Batch], torch.Tensor]:
        """Intrinsic (learning) in exploration for Proto and L2E, else extrinsic; then shaped."""
        base = self._explore if phase == "explore" and self._explore is not None else extrinsic
        if self.safety is None:
            return base
        learn = self.cfg.shaping.learn
        return SafetyShaping(
            self.safety,
            base,
            self.alpha,
            learn,
            self.safety_stats,
            self.clip,
            final_states=self.terminal == "formula",
        )

    def set_episode(self, episode: int) -> None:
        self.alpha.fill_(self.alpha_at(episode))

    def alpha_at(self, episode: int) -> float:
        """The safety coefficient of an episode (0 without the safety model)."""
        if not self.cfg.safety:
            return 0.0
        return alpha_at(episode, self.cfg.episodes_per_phase, self.cfg.shaping.alpha_start)

    @torch.no_grad()
    def episode_stats(self, buffer: ReplayBuffer, slots: np.ndarray) -> tuple[float, object]:
        """(intrinsic return, mean predicted safety or '') of the episode held in ``slots``."""
        if self.explorer is None and self.safety is None:
            return 0.0, ""
        batch = buffer.batch_at(torch.from_numpy(slots)).to(self.alpha.device)
        intrinsic = 0.0
        if self.explorer is not None:
            intrinsic = float(self.explorer.reward(batch).sum(dtype=torch.float64))
        if self.safety is None:
            return intrinsic, ""
        pred = self.safety.model(batch.obs)
        self.own_states.add(pred.cpu().numpy())
        return intrinsic, round(float(pred.mean()), 6)

    def state_dict(self) -> dict:
        return {
            "safety": self.safety.state_dict() if self.safety else None,
            "safety_input_norm": INPUT_NORM if self.safety else None,
            "explorer": self.explorer.state_dict() if self.explorer is not None else None,
            "explore_stats": self.explore_stats.state_dict(),
            "safety_stats": self.safety_stats.clone(),
            "own_states": self.own_states.state_dict(),
        }

    def load_state_dict(self, state: dict) -> None:
        if self.safety is not None:
            if state.get("safety_input_norm") != INPUT_NORM:
                raise SafexError(
                    "the run's checkpoint holds a safety model of an older safex, whose input "
                    "normalisation divides a dimension constant in the demonstrations by 1e-6: "
                    "start the run again with --force."
                )
            self.safety.load_state_dict(state["safety"])
        if self.explorer is not None:
            self.explorer.load_state_dict(state["explorer"])
        if "explore_stats" in state:  # checkpoints of an older safex have no scalars
            self.explore_stats.load_state_dict(state["explore_stats"])
            self.safety_stats.copy_(state["safety_stats"])
        if "own_states" in state:  # checkpoints of an older safex have no such diagnostics
            self.own_states.load_state_dict(state["own_states"])


# --- the loop -------------------------------------------------------------------------------


class StopRequest:
    """SIGINT/SIGTERM: finish the episode and checkpoint; a second signal stops at once."""

    def __init__(self) -> None:
        self.requested = False
        self._old: dict[int, Any] = {}

    def __enter__(self) -> StopRequest:
        for sig in (signal.SIGINT, signal.SIGTERM):
            # not the main thread (e.g. a Ray worker thread): no handler
            with contextlib.suppress(ValueError):
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, frame) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def __exit__(self, *exc) -> None:
        for sig, handler in self._old.items():
            signal.signal(sig, handler)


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


def _rng_state(env, np_rng: np.random.Generator, device: torch.device, streams: Streams) -> dict:
    state = {
        "torch": torch.get_rng_state(),
        "streams": streams.state_dict(),
        "numpy": np_rng.bit_generator.state,
        "env": env.unwrapped.np_random.bit_generator.state,
    }
    if device.type == "cuda":  # the policy's and the modules' noise is drawn on the GPU
        state["cuda"] = torch.cuda.get_rng_state(device)
    return state


def _set_rng_state(
    state: dict, env, np_rng: np.random.Generator, device: torch.device, streams: Streams
) -> None:
    torch.set_rng_state(state["torch"])
    streams.load_state_dict(state["streams"])
    np_rng.bit_generator.state = state["numpy"]
    env.unwrapped.np_random.bit_generator.state = state["env"]
    if device.type == "cuda" and "cuda" in state:
        torch.cuda.set_rng_state(state["cuda"], device)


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
    Biases (``tracking.py``).
    """
    with exclusive(Path(out)):
        return _train(cfg, Path(out), resume, force, progress, on_episode, should_stop, sync, wandb)


def _train(cfg, out, resume, force, progress, on_episode, should_stop, sync, wandb) -> RunResult:
    ckpt_path = out / "checkpoint.pt"
    if resume:
        saved = read_config(out)
        refuse_older_scheme(saved, out)
        refuse_changes(saved, cfg, out)
        if (out / "done").exists():
            raise RunExists(f"{out} holds a finished run: there is nothing to resume.", True)
        if (out / EXPLORED).exists() and cfg.phases == "explore":
            raise RunExists(
                f"{out} holds a run that finished its exploration phase: --set phases=both "
                "plays its task phase.",
                True,
            )
        if not ckpt_path.is_file():
            raise SafexError(f"{out} has no checkpoint to resume from.")
        remove_stale(out)  # what a SIGKILL left half-written
        if saved.phases != cfg.phases:  # the run is now what it will finish as
            atomic_write(out / "config.json", json.dumps(asdict(cfg), indent=2) + "\n")
    else:
        if (out / "done").exists() and not force:
            raise RunExists(f"{out} holds a finished run: pass --force to replace it.", True)
        if (out / EXPLORED).exists() and not force:
            raise RunExists(
                f"{out} holds a run that finished its exploration phase: pass --resume "
                "--set phases=both to play its task phase, or --force to replace it.",
                cfg.phases == "explore",
            )
        if ckpt_path.exists() and not force:
            raise RunExists(f"{out} holds an unfinished run: pass --resume or --force.", False)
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
    result = _learn(cfg, out, resume, progress, on_episode, should_stop, sync, wandb, mirror)
    if result.finished:
        explored_only = cfg.phases == "explore" and result.episodes == cfg.episodes_per_phase
        (out / (EXPLORED if explored_only else "done")).touch()
        if not explored_only:
            (out / EXPLORED).unlink(missing_ok=True)
        if sync is not None:
            sync()
    return result


def _learn(cfg, out, resume, progress, on_episode, should_stop, sync, wandb, mirror) -> RunResult:
    """The run's loop, with its signals, progress and callbacks (see :func:`train`)."""
    finished = False
    try:
        run = Run(cfg, out, resume)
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
    finally:
        if mirror is not None:
            mirror.close(finished)
    return RunResult(out, run.episode, run.env_steps, finished)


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
            sac = ReferenceSAC if cfg.impl == "reference" else SAC
            self.agent = sac(
                obs_dim, act_dim, env.action_space.low, env.action_space.high, cfg.sac,
                cfg.device, cfg.batch_size,
            )  # fmt: skip
        self.agent.policy_generator = streams.torch["policy"]
        self.agent.update_generator = streams.torch["update"]
        self.update = torch.compile(self.agent.update) if cfg.compile else self.agent.update
        self.rewards = Rewards(cfg, obs_dim, act_dim, self.device, streams)
        self.buffer = ReplayBuffer(
            cfg.buffer_size,
            obs_dim,
            act_dim,
            stream_seed(cfg.seed, "buffer"),
            self.rewards.label_c,
            self.rewards.label_eps,
            self.rewards.terminal,
        )
        self.sac_stats = StepStats(SAC_SUMS, self.device)  # summed per update, for scalars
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
        self.reward_fn = self.rewards.reward_fn(self.phase)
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
            self.sac_stats.add(self.update(batch, self.reward_fn, noise=noise))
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
            self.phase, self.reward_fn = "task", self.rewards.reward_fn("task")
        self.rewards.set_episode(self.episode)
        return row

    def checkpoint(self) -> None:
        self.buffer_file = save_checkpoint(
            self.out / "checkpoint.pt",
            {
                "agent": self.agent.state_dict(),
                "buffer": self.buffer.state_dict(),
                "rng": _rng_state(self.env, self.np_rng, self.device, self.streams),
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
        _set_rng_state(state["rng"], self.env, self.np_rng, self.device, self.streams)
        self.episode, self.env_steps = state["episode"], state["env_steps"]
        self.wall_offset = state["wall_s"]
        if "sac_stats" in state:  # checkpoints of an older safex have no scalars
            self.sac_stats.load_state_dict(state["sac_stats"])
        self.obs, _ = self.env.reset()
        trim_log(self.out / "episodes.csv", self.episode)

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


class Callback:
    """What a run tells its observers (as Stable-Baselines3's callbacks): each step, each
    finished episode (with its log row) and each checkpoint, before it is written."""

    def on_step(self, run: Run) -> None: ...

    def on_episode(self, run: Run, row: dict[str, Any]) -> None: ...

    def on_checkpoint(self, run: Run) -> None: ...

    def after_checkpoint(self, run: Run) -> None: ...

    def close(self) -> None: ...


class SyncCallback(Callback):
    """After each checkpoint, the run directory goes to storage (``storage.py``)."""

    def __init__(self, sync: Callable[[], None]):
        self.sync = sync

    def after_checkpoint(self, run: Run) -> None:
        self.sync()


class ScalarsCallback(Callback):
    """The training scalars (``scalars.py``) every ``log_every`` steps, and each episode's
    return and length in TensorBoard; flushed before each checkpoint, so that the checkpoint
    never covers events that are not on disk."""

    def __init__(self, run: Run, mirror: WandbMirror | None = None):
        self.mirror = mirror  # Weights & Biases, when asked for (tracking.py)
        tags = list(SAC_TAGS)
        tags += list(run.rewards.explore_tags)
        tags += list(SAFETY_TAGS) if run.rewards.safety is not None else []
        resumed = run.env_steps if run.env_steps > 0 else None
        self.log = ScalarLog(run.out, [*tags, "charts/SPS"], resumed)
        self.window = (time.perf_counter(), run.env_steps)  # for steps/s

    def on_step(self, run: Run) -> None:
        if run.env_steps % run.cfg.log_every:
            return
        updates = run.sac_stats.count
        values: dict[str, float | str] = {}
        sac = run.sac_stats.take()
        if sac is not None:
            means = sac_means(sac, run.cfg.batch_size, run.agent.target_entropy)
            values.update(zip(SAC_TAGS, means, strict=True))
        values.update(run.rewards.scalars(updates))
        now = time.perf_counter()
        values["charts/SPS"] = (run.env_steps - self.window[1]) / max(now - self.window[0], 1e-9)
        self.window = (now, run.env_steps)
        self.log.write(run.env_steps, values)
        if self.mirror is not None:
            self.mirror.scalars(run.env_steps, values)

    def on_episode(self, run: Run, row: dict[str, Any]) -> None:
        self.log.episode(run.env_steps, row["length"], float(row["return"]))
        if self.mirror is not None:
            self.mirror.episode(run.env_steps, row)

    def on_checkpoint(self, run: Run) -> None:
        self.log.flush()

    def close(self) -> None:
        self.log.close()


class ProgressCallback(Callback):
    """The progress bar: episodes done, and the last 10 episodes' length, return and speed."""

    def __init__(self, run: Run, bar):
        self.bar = bar
        self.job = bar.add_task(
            f"{run.cfg.algo} {run.cfg.task} seed {run.cfg.seed}",
            total=run.total_episodes,
            completed=run.episode,
            stats="",
            unit="ep",
        )
        self.recent: deque[tuple[int, float]] = deque(maxlen=10)
        self.since, self.steps = time.perf_counter(), 0

    def on_episode(self, run: Run, row: dict[str, Any]) -> None:
        length, ret = row["length"], float(row["return"])
        self.recent.append((length, ret))
        self.steps += length
        now = time.perf_counter()
        self.bar.update(
            self.job,
            completed=run.episode,
            stats=(
                f"{run.phase}  len {np.mean([r[0] for r in self.recent]):.0f}  "
                f"return {np.mean([r[1] for r in self.recent]):.1f}  "
                f"{self.steps / max(now - self.since, 1e-9):.0f} steps/s"
            ),
        )
        if now - self.since > 10:
            self.since, self.steps = now, 0


def prepare_safety(cfg: RunConfig, progress: bool = True) -> RunConfig:
    """Check the safety options; pretrain on ``demos`` (or reuse that pretraining) if asked."""
    if not cfg.safety:
        if cfg.demos or cfg.safety_model:
            raise SafexError("--demos and --safety-model are for runs with --safety.")
        return cfg
    if cfg.safety_model:
        load_safety_model(Path(cfg.safety_model), cfg.env_id, resolve_task(cfg.env_id).obs_dim)
        return cfg
    if not cfg.demos:
        raise SafexError(
            "--safety needs the demonstrations (--demos FILE) or a pretrained "
            "model (--safety-model PATH)."
        )
    env_id = read_attrs(cfg.demos)["env_id"]
    if env_id != cfg.env_id:
        raise SafexError(f"{cfg.demos} holds demonstrations of {env_id}, not {cfg.env_id}.")
    result = pretrain(
        Path(cfg.demos),
        epochs=cfg.pretrain_epochs,
        val_every=cfg.val_every,
        seed=0,
        batch_size=cfg.pretrain_batch_size,
        lr=cfg.pretrain_lr,
        progress=progress,
        reuse=True,
        threads=cfg.threads,
    )
    return dataclasses.replace(cfg, safety_model=str(result.model_path))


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
    **overrides: Any,
) -> RunResult:
    """``safex train``: a new run from a profile, ``settings`` (``--set``) and options, or the
    resumption of one.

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
            wandb=target,
        )  # fmt: skip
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
        wandb=target,
    )  # fmt: skip


def _storage_sync(uri: str, rel: Path, out: Path, resume: bool, force: bool) -> Callable[[], None]:
    """Bring the run's copy in storage to ``out`` (refusing as a local run would), and return
    what copies ``out`` back."""
    from safex_cli.storage import Storage

    store, key = Storage(uri), rel.as_posix()
    where = f"{uri.rstrip('/')}/{key}"
    if force:
        store.delete_run(key)
    elif store.exists(f"{key}/done"):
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


# --- trained policies: loading, demonstrators, evaluation -----------------------------------


def load_agent(path: Path) -> tuple[SAC, RunConfig]:
    """The agent of a run directory (or of its ``checkpoint.pt``), with the run's config."""
    path = Path(path)
    run = path.parent if path.is_file() else path
    cfg = read_config(run)
    state = load_checkpoint(run / "checkpoint.pt" if path.is_dir() else path)
    env = make_env(cfg.env_id, env_kwargs=cfg.env_kwargs)
    agent = SAC(
        env.observation_space.shape[0],
        env.action_space.shape[0],
        env.action_space.low,
        env.action_space.high,
        cfg.sac,
    )
    env.close()
    try:
        agent.load_state_dict(state["agent"])
    except (KeyError, RuntimeError) as e:
        raise SafexError(f"{path} does not hold a SAC agent that matches its config.json.") from e
    return agent, cfg


def load_policy(
    path: Path,
    env_id: str | None = None,
    deterministic: bool = False,
    env_kwargs: dict[str, Any] | None = None,
):
    """A policy (observation -> action) from a run directory or checkpoint; with ``env_id``,
    refused unless it is the run's environment, and with ``env_kwargs`` too, unless that
    environment so made has the observations and actions the policy was trained on."""
    agent, cfg = load_agent(path)
    if env_id is not None and cfg.env_id != env_id:
        raise SafexError(f"{path} holds a policy for {cfg.env_id}, not {env_id}.")
    if env_id is not None and env_kwargs is not None:
        env = make_env(env_id, env_kwargs=env_kwargs)
        shapes = env.observation_space.shape[0], env.action_space.shape[0]
        env.close()
        if shapes != (agent.obs_dim, agent.act_dim):
            made, wanted = (
                env_kwargs_text(k) or "its default arguments" for k in (cfg.env_kwargs, env_kwargs)
            )
            raise SafexError(
                f"{path} holds a policy of {agent.obs_dim} observations and {agent.act_dim} "
                f"actions ({env_id} with {made}), but {env_id} with {wanted} has {shapes[0]} "
                f"and {shapes[1]}: record with the arguments it was trained with."
            )
    return lambda obs: agent.act(obs, deterministic=deterministic)


def evaluate(policy, env_id: str, episodes: int = 5, seed: int = 10_000) -> float:
    """Mean return of ``policy`` over ``episodes`` episodes (seeded, capped like training)."""
    env = make_env(env_id)
    returns = []
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        total, done = 0.0, False
        while not done:
            obs, r, term, trunc, _ = env.step(policy(obs))
            total += float(r)
            done = term or trunc
        returns.append(total)
    env.close()
    return float(np.mean(returns))
