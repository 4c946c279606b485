"""Pretraining the safety model on demonstrations, and loading a pretrained one.

The network (``safety/learner.py``, its backend ``safety/learner_fast.py``, which pretrains) is
the paper's MLP with two hidden layers of 256 and one output, L2 loss (docs/design.md). Inputs are
normalised with the statistics of the training split, saved with the model: a dimension that
never moves in the demonstrations is left unscaled (its spread is taken as 1, not divided by a
vanishing one) and every normalised input is clipped to [-10, 10], as Stable-Baselines3's
``VecNormalize`` clips (docs/methods.md: safex's departure). Pretraining splits
the demonstrations by episode (seeded), validates every ``val_every`` epochs and keeps the best
validation checkpoint, since 90 demonstrations are few and the network over-fits them.
"""

from __future__ import annotations

import copy
import csv
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from safex_cli.backends import pick
from safex_cli.config import DEFAULT_THREADS
from safex_cli.demos.store import (
    ASSUMED,
    DemoSet,
    assumption_notes,
    read_attrs,
    read_demos,
    refuse_success,
    summarize,
    terminal_reading,
)
from safex_cli.demos.whole import incomplete
from safex_cli.envs import env_kwargs_said
from safex_cli.errors import Interrupted, SafexError
from safex_cli.files import exclusive, replacing
from safex_cli.interrupts import StopRequest
from safex_cli.progress import note, progress_bar
from safex_cli.safety.learner import CLIP, SafetyLearner, SafetyModel

# The input normalisation's version, kept in every model file: a model of an older safex (which
# divided a dimension constant in the demonstrations by 1e-6) is neither reused nor resumed.
INPUT_NORM = f"spread-or-1,clip-{CLIP:g}"


def input_spread(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The spread each input dimension is divided by, and the mask of the constant dimensions.

    A dimension is constant where its standard deviation is below float32's resolution of its
    mean (1e-6 of it, or of 1 near 0): the demonstrations never moved in it (a Humanoid's contact
    forces of bodies that touch nothing, a body's mass). Its spread is 1, the observation's own
    units, so that an agent's state that moves there is not multiplied by a million. Every other
    dimension keeps ``std + 1e-6`` (as before the guard: a model without constant dimensions
    computes the same numbers). ``x``: (states, dims), float32 as the model sees it.
    """
    x64 = np.asarray(x, dtype=np.float64)
    std64, mean64 = x64.std(0), x64.mean(0)
    constant = std64 <= 1e-6 * np.maximum(1.0, np.abs(mean64))
    spread = np.asarray(x, dtype=np.float32).std(0) + np.float32(1e-6)
    return np.where(constant, np.float32(1.0), spread).astype(np.float32), constant


def rank_corr(pred: np.ndarray) -> float:
    """How well an episode's predictions ``pred[i] = theta(s_i)`` order its states by how far
    they are from the end: the Spearman correlation between ``theta(s_i)`` and ``-i``. 1 where
    every state is predicted safer than the next (as the labels are), near 0 where the model
    cannot tell them apart; NaN for an episode of one state or constant predictions."""
    pred = np.asarray(pred, dtype=np.float64)
    if len(pred) < 2 or np.ptp(pred) == 0:
        return float("nan")
    from scipy.stats import spearmanr

    return float(spearmanr(pred, -np.arange(len(pred))).statistic)


def mean_rank_corr(model: SafetyModel, episodes: list[np.ndarray]) -> float:
    """:func:`rank_corr` averaged over episodes (arrays of observations), NaNs left out."""
    with torch.no_grad():
        values = [
            rank_corr(model(torch.from_numpy(o.astype(np.float32))).numpy()) for o in episodes
        ]
    values = [v for v in values if not np.isnan(v)]
    return float(np.mean(values)) if values else float("nan")


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


@dataclass
class PretrainResult:
    model_path: Path
    best_epoch: int
    best_val_loss: float
    val_rank_corr: float = float("nan")  # the kept model's, on the validation episodes
    constant_dims: int = 0  # input dimensions that never move in the training split (unscaled)


def _states(demos: DemoSet, episodes: list[int]) -> tuple[np.ndarray, np.ndarray]:
    obs = np.concatenate([demos.episodes[k].observations for k in episodes]).astype(np.float32)
    labels = np.concatenate([demos.episodes[k].safety for k in episodes]).astype(np.float32)
    return obs, labels


def default_model_path(demo_file: Path) -> Path:
    """``data/models/<demo file stem>/safety.pt`` (``data/models/<folder>/<stem>/`` for a file in
    a sub-folder of ``demos``, as each reproduce profile keeps its own); pretrain.csv and
    pretrain.png go beside it."""
    demo_file = Path(demo_file)
    folder = demo_file.parent
    if folder.name != "demos" and folder.parent.name == "demos":
        return Path("data/models") / folder.name / demo_file.stem / "safety.pt"
    return Path("data/models") / demo_file.stem / "safety.pt"


def too_few(demo_file: Path | str, episodes: int, val_episodes: int) -> str | None:
    """Why ``episodes`` are too few to hold out ``val_episodes`` and train on one more, naming
    the options that hold out fewer; None when they are enough."""
    if val_episodes >= 1 and episodes >= val_episodes + 1:
        return None
    fewer = (
        f", or hold out fewer: --val-episodes {max(1, episodes // 2)} to safex pretrain, "
        f"--set val_episodes={max(1, episodes // 2)} to safex train --demos"
        if episodes >= 2 else ""
    )  # fmt: skip
    return (
        f"{demo_file} has {episodes} episodes: too few for {val_episodes} validation episodes "
        f"and at least one for training; record more{fewer}."
    )


def pretrain(
    demo_file: Path,
    epochs: int = 1000,
    val_every: int = 100,
    val_episodes: int = 10,
    seed: int = 0,
    out: Path | None = None,
    batch_size: int = 4096,
    lr: float = 1e-3,
    progress: bool = True,
    reuse: bool = False,
    threads: int = DEFAULT_THREADS,
) -> PretrainResult:
    """Pretrain the safety model on a demonstration file; write the model, its CSV and plot.

    With ``reuse``, a model already at ``out`` made from the same file (by content hash) with the
    same options (``threads`` included: they change the numbers) and this safex's input
    normalisation is kept as it is. A file that is not whole (its demonstrator did not finish,
    or its recording was stopped: ``demos.whole.incomplete``) is refused.

    Raises:
        Interrupted: Ctrl-C or SIGTERM stopped it (at the end of an epoch): nothing is written.
    """
    demo_file = Path(demo_file)
    out = Path(out) if out is not None else default_model_path(demo_file)
    if threads < 1:
        raise SafexError(f"--threads must be at least 1, not {threads}.")
    attrs = read_attrs(demo_file)  # before the lock: nothing written
    refuse_success(attrs, demo_file)
    why = incomplete(attrs, demo_file)
    if why is not None:
        raise SafexError(why)
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        # the handler first: once the lock is held, Ctrl-C stops at the end of an epoch
        with StopRequest() as stop, exclusive(out):
            return _pretrain(demo_file, out, epochs, val_every, val_episodes, seed, batch_size,
                             lr, progress, reuse, threads, stop)  # fmt: skip
    finally:
        torch.set_num_threads(before)


def _pretrain(
    demo_file, out, epochs, val_every, val_episodes, seed, batch_size, lr, progress, reuse, threads,
    stop,
) -> PretrainResult:  # fmt: skip
    options = {
        "epochs": epochs,
        "val_every": val_every,
        "val_episodes": val_episodes,
        "seed": seed,
        "batch_size": batch_size,
        "lr": lr,
        "threads": threads,
    }
    if epochs < 1 or val_every < 1:
        raise SafexError("--epochs and --val-every must be at least 1.")
    demos = read_demos(demo_file)
    summary = summarize(demos)
    for text in assumption_notes(summary):  # what the labels then measure
        note(text)
    digest = file_sha256(demo_file)
    for name in (out.name + ".tmp", "pretrain.csv.tmp", "pretrain.tmp.png"):  # a SIGKILL's
        (out.parent / name).unlink(missing_ok=True)
    kept = _reused(out, digest, options) if reuse else None
    if kept is not None:
        return kept
    n = len(demos.episodes)
    why = too_few(demo_file, n, val_episodes)
    if why is not None:
        raise SafexError(why)
    rng = np.random.default_rng(seed)
    order = rng.permutation(n)
    val_ids, train_ids = (
        sorted(order[:val_episodes].tolist()),
        sorted(order[val_episodes:].tolist()),
    )
    x_train, y_train = _states(demos, train_ids)
    x_val, y_val = _states(demos, val_ids)

    torch.manual_seed(seed)
    model = pick(SafetyModel, "auto")(x_train.shape[1])  # pretraining runs the backend
    model.obs_mean.copy_(torch.from_numpy(x_train.mean(0)))
    spread, constant = input_spread(x_train)
    model.obs_std.copy_(torch.from_numpy(spread))
    learner = pick(SafetyLearner, "auto")(model, lr=lr)
    xt, yt = torch.from_numpy(x_train), torch.from_numpy(y_train)
    xv, yv = torch.from_numpy(x_val), torch.from_numpy(y_val)
    val_obs = [demos.episodes[k].observations for k in val_ids]
    best, history = _fit(learner, (xt, yt), (xv, yv), val_obs, epochs, val_every, batch_size, seed,
                         progress, stop, out)  # fmt: skip
    model.load_state_dict(best[2])
    out.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "state_dict": model.state_dict(),
        "obs_dim": int(x_train.shape[1]),
        "env_id": demos.env_id,
        "task": str(demos.attrs.get("task", demos.env_id)),
        "demo_file": str(demo_file),
        "demo_sha256": digest,
        "options": options,
        "train_episodes": train_ids,
        "val_episodes": val_ids,
        "best_epoch": best[1],
        "best_val_loss": best[0],
        "best_val_rank_corr": best[3],
        "label_range": [float(y_train.min()), float(y_train.max())],  # for shaping.clip
        "input_norm": INPUT_NORM,
        "constant_dims": np.flatnonzero(constant).tolist(),
        "safety_c": float(demos.attrs["safety_c"]),
        "safety_eps": float(demos.attrs["safety_eps"]),
        "safety_terminal": terminal_reading(demos.attrs, demo_file),
        "env_kwargs": json.loads(demos.attrs.get("env_kwargs") or "{}"),  # its environment's
        # what train --safety repeats of the paper's assumptions these demonstrations break
        "assumptions": {k: summary[k] for k in ASSUMED},
    }
    # the model last: a model file always has its history and figure beside it
    csv_path, png_path = out.parent / "pretrain.csv", out.parent / "pretrain.png"
    with replacing(csv_path) as w:
        _write_history(w.tmp, history)
    with replacing(png_path, png_path.with_name(png_path.stem + ".tmp.png")) as w:
        _plot(w.tmp, history, model, demos, val_ids)
    with replacing(out) as w:
        torch.save(payload, w.tmp)
    return PretrainResult(
        out, best[1], best[0], val_rank_corr=best[3], constant_dims=int(constant.sum())
    )


def _reused(out: Path, digest: str, options: dict) -> PretrainResult | None:
    """The model at ``out``, where it was pretrained from the same file (``digest``) with the
    same ``options`` and this safex's input normalisation; else None (pretrain anew)."""
    if not out.is_file():
        return None
    try:
        saved = torch.load(out, weights_only=True)
    except Exception:  # a damaged or foreign file, whatever torch makes of it: train anew
        return None
    same = isinstance(saved, dict) and "best_epoch" in saved and "best_val_loss" in saved
    same = same and saved.get("input_norm") == INPUT_NORM  # an older safex's: pretrain again
    if not (same and saved.get("demo_sha256") == digest and saved.get("options") == options):
        return None
    return PretrainResult(
        out,
        saved["best_epoch"],
        saved["best_val_loss"],
        val_rank_corr=saved.get("best_val_rank_corr", float("nan")),
        constant_dims=len(saved.get("constant_dims", [])),
    )


def _fit(
    learner, train, val, val_obs, epochs, val_every, batch_size, seed, progress, stop, out
) -> tuple[tuple[float, int, dict, float], list[tuple]]:  # fmt: skip
    """The epochs of pretraining: minibatch L2 steps on ``train`` (states, labels), validated on
    ``val`` every ``val_every`` epochs and at the last; returns the best validation (loss, epoch,
    weights, rank correlation) and a row per epoch (:func:`_write_history`)."""
    (xt, yt), (xv, yv) = train, val
    model = learner.model
    gen = torch.Generator().manual_seed(seed)
    history: list[tuple[int, float, float | None, float | None]] = []
    best: tuple[float, int, dict, float] | None = None
    with progress_bar(progress) as bar:
        job = bar.add_task("pretrain safety", total=epochs, stats="", unit="epoch")
        for epoch in range(1, epochs + 1):
            if stop.requested:
                raise Interrupted(
                    f"stopped pretraining {out} at epoch {epoch - 1} of {epochs}: nothing "
                    "written; the same command pretrains it again."
                )
            perm = torch.randperm(len(xt), generator=gen)
            total = torch.zeros(())
            for i in range(0, len(xt), batch_size):
                idx = perm[i : i + batch_size]
                _, loss = learner.step(xt[idx], yt[idx], with_loss=True)
                total += loss * len(idx)
            train_loss = float(total) / len(xt)
            val_loss = val_rank = None
            if epoch % val_every == 0 or epoch == epochs:
                with torch.no_grad():
                    val_loss = float((model(xv) - yv).square().mean())
                val_rank = mean_rank_corr(model, val_obs)
                if best is None or val_loss < best[0]:
                    best = (val_loss, epoch, copy.deepcopy(model.state_dict()), val_rank)
            history.append((epoch, train_loss, val_loss, val_rank))
            bar.update(
                job,
                advance=1,
                stats=f"train {train_loss:.2e}  val "
                + (f"{best[0]:.2e} (best, epoch {best[1]})" if best else "-"),
            )
    assert best is not None  # the last epoch always validates
    return best, history


def _write_history(path: Path, history: list[tuple]) -> None:
    """A row per epoch: the losses, and at each validation the validation episodes' mean
    :func:`rank_corr` (empty between validations)."""
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["epoch", "train_loss", "val_loss", "val_rank_corr"])
        for epoch, tr, va, rank in history:
            w.writerow([epoch, repr(tr), *("" if v is None else repr(v) for v in (va, rank))])


def _plot(path: Path, history, model: SafetyModel, demos: DemoSet, val_ids: list[int]) -> None:
    val_obs = [demos.episodes[k].observations for k in val_ids]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    epochs = [h[0] for h in history]
    ax1.plot(epochs, [h[1] for h in history], label="train")
    val = [(h[0], h[2]) for h in history if h[2] is not None]
    ax1.plot([v[0] for v in val], [v[1] for v in val], "o-", label="validation")
    ax1.set(xlabel="epoch", ylabel="L2 loss", yscale="log", title="Safety model pretraining")
    ax1.legend(loc="upper left")
    ranks = [(h[0], h[3]) for h in history if h[3] is not None]
    twin = ax1.twinx()  # does the model order the validation states as the labels do?
    twin.plot([r[0] for r in ranks], [r[1] for r in ranks], "s:", color="C3")
    twin.set_ylabel("validation rank correlation with -i", color="C3")
    twin.set_ylim(-1.05, 1.05)
    for k, color in zip(val_ids[:3], ("C0", "C1", "C2"), strict=False):
        ep = demos.episodes[k]
        with torch.no_grad():
            pred = model(torch.from_numpy(ep.observations.astype(np.float32))).numpy()
        ax2.plot(ep.safety, color=color, label=f"episode {k}: true")
        ax2.plot(pred, color=color, linestyle="--", label=f"episode {k}: predicted")
    ax2.set(
        xlabel="step in episode",
        ylabel="safety",
        title=f"Validation episodes (rank correlation {mean_rank_corr(model, val_obs):+.2f})",
    )
    ax2.legend(fontsize=7)
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=100, format="png")
    finally:
        plt.close(fig)


def load_safety_model(
    path: Path,
    env_id: str | None = None,
    obs_dim: int | None = None,
    kind: type[SafetyModel] | None = None,
    env_kwargs: dict[str, Any] | None = None,
) -> tuple[SafetyModel, dict[str, Any]]:
    """A pretrained model and its metadata; refuses a damaged file, one for another task, or
    (given ``env_kwargs``) one pretrained on demonstrations made with other environment
    arguments. The model is a ``kind`` (``backends.pick``'s: by default the one a run with
    ``impl=auto`` builds)."""
    path = Path(path)
    if not path.is_file():
        raise SafexError(f"{path} does not exist.")
    try:
        saved = torch.load(path, weights_only=True, map_location="cpu")
        model = (kind or pick(SafetyModel, "auto"))(int(saved["obs_dim"]))
        model.load_state_dict(saved["state_dict"])
    except Exception as e:
        raise SafexError(f"{path} is not a safety model, or it is damaged.") from e
    if saved.get("input_norm") != INPUT_NORM:
        raise SafexError(
            f"{path} was pretrained by an older safex, whose input normalisation divides a "
            "dimension constant in the demonstrations by 1e-6: pretrain it again with safex "
            "pretrain."
        )
    if env_id is not None and saved["env_id"] != env_id:
        raise SafexError(f"{path} is a safety model for {saved['env_id']}, not {env_id}.")
    if obs_dim is not None and saved["obs_dim"] != obs_dim:
        raise SafexError(f"{path} expects observations of size {saved['obs_dim']}, not {obs_dim}.")
    made_in = saved.get("env_kwargs", {})
    if env_kwargs is not None and made_in != env_kwargs:
        raise SafexError(
            f"{path} was pretrained on demonstrations of {saved['env_id']} with "
            f"{env_kwargs_said(made_in)}, not with "
            f"{env_kwargs_said(env_kwargs)}."
        )
    return model, saved
