"""Every setting of a run, typed and documented once, here.

A run's configuration is a :class:`RunConfig`: the run's own settings plus one section per
learner (``sac``, ``proto``, ``l2e``, ``shaping``). It is saved whole as ``config.json``. Any
setting but the run's identity (task, algorithm, safety, seed, profile) can be changed with
``--set key=value`` (``sac.lr=1e-3``, ``warmup_steps=300``) or a grid's ``[set]`` table; a
profile is a named set of such values. ``safex settings`` lists them all with their defaults.
"""

from __future__ import annotations

import dataclasses
import math
import os
import types
import typing
from dataclasses import asdict, dataclass, field
from typing import Any

from safex_cli.algorithms import REGISTRY
from safex_cli.errors import SafexError, did_you_mean, unknown
from safex_cli.tasks import TASK_HELP, TASKS


def setting(default: Any, help: str, **bounds: Any) -> Any:
    """A dataclass field with its help text; ``bounds``: ``min``/``max`` (inclusive),
    ``gt``/``lt`` (exclusive), ``choices``, checked by :func:`check_config`."""
    return field(default=default, metadata={"help": help, **bounds})


# Torch threads when a command is not told (--threads, --set threads=): 2, or the environment's
# SAFEX_THREADS, for a machine whose cores are shared out another way (the test suite runs two
# tests at a time on 2 cores, each on one thread: two processes of 2 threads each on 2 cores run
# far slower than twice one). The threads are recorded in every run's config.json.
THREADS_ENV = "SAFEX_THREADS"


def threads_env_error() -> str | None:
    """The sentence for a SAFEX_THREADS that is not a whole number of at least 1, else None."""
    raw = os.environ.get(THREADS_ENV)
    if not raw or (raw.strip().isdigit() and int(raw) >= 1):  # unset or empty: the default
        return None
    return f"{THREADS_ENV} must be a whole number of at least 1, not {raw!r}."


DEFAULT_THREADS = 2  # with an unusable SAFEX_THREADS too: every command refuses it (cli.main)
if os.environ.get(THREADS_ENV) and threads_env_error() is None:
    DEFAULT_THREADS = int(os.environ[THREADS_ENV])


# How a run draws its random numbers (streams.py); config.json's "rng". A run of an older safex
# has none: read back as "global", one generator for everything.
RNG_SCHEME = "streams"

# The learners' sections. They live here, not in the learners' files, so that reading the
# configuration (the command line's help, `safex settings`) does not load torch.


@dataclass
class SACConfig:
    """SAC's settings (``--set sac.<name>=...``); the defaults are the SAC paper's (Table 1)."""

    lr: float = setting(3e-4, "Adam learning rate of the critics, the actor and alpha.", gt=0)
    tau: float = setting(0.005, "Polyak step of the target critics.", gt=0, max=1)
    gamma: float = setting(0.99, "Discount factor.", min=0, lt=1)
    hidden: int = setting(256, "Units in each of the two hidden layers (actor and critics).", min=1)
    init_alpha: float = setting(1.0, "Initial entropy coefficient.", gt=0)


@dataclass
class ProtoConfig:
    """Proto's settings (``--set proto.<name>=...``); the defaults are URLB's ``proto.yaml``."""

    pred_dim: int = setting(128, "Size of the predictor's embedding.", min=1)
    proj_hidden: int = setting(512, "Hidden units of the projector.", min=1)
    num_protos: int = setting(512, "Number of prototypes.", min=1)
    queue_size: int = setting(2048, "Embeddings kept for the kNN reward.", min=1)
    topk: int = setting(3, "k of the kNN reward.", min=1)
    temperature: float = setting(0.1, "Softmax temperature of the prototype assignment.", gt=0)
    target_tau: float = setting(0.05, "EMA step of the target predictor.", gt=0, max=1)
    lr: float = setting(1e-4, "Adam learning rate of predictor, projector and prototypes.", gt=0)
    exclude_own_copies: bool = setting(
        True, "Leave a state's own freshly queued copy out of its kNN (safex's remedy)."
    )


@dataclass
class L2EConfig:
    """L2E's settings (``--set l2e.<name>=...``); the defaults are URLB's ``disagreement.yaml``."""

    n_models: int = setting(5, "Forward models in the ensemble.", min=2)
    hidden: int = setting(1024, "Hidden units of each forward model.", min=1)
    lr: float = setting(1e-4, "Adam learning rate of the forward models.", gt=0)


@dataclass
class RNDConfig:
    """RND's settings (``--set rnd.<name>=...``); the defaults are URLB's ``rnd.yaml``."""

    hidden: int = setting(1024, "Hidden units of the predictor and the target.", min=1)
    rep_dim: int = setting(512, "Size of their output.", min=1)
    lr: float = setting(1e-4, "Adam learning rate of the predictor.", gt=0)
    scale: float = setting(1.0, "Factor of the normalised prediction error.", gt=0)
    clip: float = setting(5.0, "Normalised states are clipped to [-clip, clip].", gt=0)


@dataclass
class ICMConfig:
    """ICM's settings (``--set icm.<name>=...``); the defaults are URLB's ``icm.yaml``."""

    hidden: int = setting(1024, "Hidden units of the forward and the inverse model.", min=1)
    lr: float = setting(1e-4, "Adam learning rate of both models.", gt=0)
    scale: float = setting(1.0, "Factor of the forward error inside the reward's log.", gt=0)


@dataclass
class APTConfig:
    """APT's settings (``--set apt.<name>=...``); the defaults are URLB's ``state_apt.yaml``."""

    knn_k: int = setting(12, "Nearest neighbours of a state in the batch.", min=1)
    knn_clip: float = setting(
        1e-4, "Subtracted from each normalised distance, floored at 0 (negative: no clip)."
    )
    knn_avg: bool = setting(True, "Average the k distances (false: the k-th alone).")
    knn_rms: bool = setting(True, "Divide the distances by their running mean.")


# shaping.form: how the safety model's prediction shapes a reward r, named and written out for the
# help texts and the report without loading torch (safety/shaping.py computes each)
SHAPING_FORMS = {
    "paper": ("the paper's form", "r * (1 + alpha * safety(s))"),
    "sign_aware": ("the sign-aware form", "r + alpha * safety(s) * |r|"),
}


@dataclass
class ShapingConfig:
    """How the safety model shapes a run's reward (``--set shaping.<name>=...``)."""

    learn: bool = setting(
        True,
        "Keep training the model on the agent's own labelled states, one step per batch "
        "(false: the pretrained model, frozen).",
    )
    lr: float = setting(3e-4, "Adam learning rate of the model while it learns alongside.", gt=0)
    alpha_start: float = setting(
        1.0,
        "alpha at the first episode, falling linearly to 0 over the exploration phase (0: the "
        "safety model shapes nothing, the run draws the plain run's numbers).",
        min=0,
    )
    terminal_label: str = setting(
        "model",
        "How the run labels a terminated episode's final observation: model (the reading the "
        "safety model was pretrained with), zero or formula (refused where it contradicts the "
        "model's). Under formula the model, learning alongside, also learns those states.",
        choices=("model", "zero", "formula"),
    )
    form: str = setting(
        "paper",
        "How the prediction shapes the reward r: paper, r * (1 + alpha * safety) (with a "
        "negative r it lowers the reward of safe states), or sign_aware, r + alpha * safety * "
        "|r| (the same for r >= 0; it raises a negative r in safe states).",
        choices=tuple(SHAPING_FORMS),
    )
    clip: bool = setting(
        False,
        "Clip the model's prediction to the range of the labels it was pretrained on before it "
        "shapes the reward (false: unbounded, as the paper leaves it).",
    )


@dataclass
class RunConfig:
    """Everything that defines a run; saved as ``config.json``."""

    task: str = setting("", f"The task's short name or Gymnasium id: {TASK_HELP}")
    env_id: str = setting("", "The Gymnasium id the task resolves to.")
    algo: str = setting("sac", "The learner: a name in the registry (algorithms.py).")
    safety: bool = setting(False, "Shape the reward with the safety model.")
    seed: int = setting(0, "Seed of everything random in the run.", min=0)
    profile: str = setting("paper", "The named budget these values started from.")
    episodes_per_phase: int = setting(2500, "Episodes of each phase (exploration, task).", min=1)
    phases: str = setting(
        "both",
        "The phases a run plays: both, or explore (it ends after its exploration phase, marked "
        "'explored'; --resume --set phases=both plays its task phase later, as if never "
        "stopped).",
        choices=("both", "explore"),
    )
    warmup_steps: int = setting(5000, "Uniform-random steps before learning starts.", min=0)
    batch_size: int = setting(256, "Minibatch of every learner (SAC, module, safety).", min=1)
    buffer_size: int = setting(1_000_000, "Replay buffer capacity in transitions.", min=1)
    checkpoint_every: int = setting(100, "Checkpoint every this many episodes.", min=1)
    log_every: int = setting(1000, "Write the training scalars every this many steps.", min=1)
    max_env_steps: int | None = setting(None, "Stop early after this many steps.", min=1)
    threads: int = setting(
        DEFAULT_THREADS, f"Torch threads (2 unless ${THREADS_ENV} says otherwise).", min=1
    )
    device: str = setting("cpu", "Where the networks run.", choices=("cpu", "cuda"))
    compile: bool = setting(False, "torch.compile the update (~40 s once, ~1.5x faster after).")
    impl: str = setting(
        "auto",
        "Which implementation of the learners runs: auto (the hand-written backend where there "
        "is one: agents/*_fast.py, safety/learner_fast.py), or reference (the plain modules, "
        "autograd and torch.optim: agents/sac.py, proto.py, l2e.py, safety/learner.py; slower, "
        "for reading and changing a method).",
        choices=("auto", "reference"),
    )
    safety_model: str | None = setting(None, "The pretrained safety model (with safety).")
    demos: str | None = setting(None, "Demonstrations to pretrain it on first (with safety).")
    pretrain_epochs: int = setting(1000, "Pretraining epochs (with demos).", min=1)
    val_every: int = setting(100, "Pretraining validates every this many epochs.", min=1)
    pretrain_batch_size: int = setting(4096, "Pretraining minibatch of labelled states.", min=1)
    pretrain_lr: float = setting(1e-3, "Pretraining Adam learning rate.", gt=0)
    val_episodes: int = setting(
        10, "Demonstration episodes pretraining holds out for validation (with demos).", min=1
    )
    sac: SACConfig = field(default_factory=SACConfig)
    proto: ProtoConfig = field(default_factory=ProtoConfig)
    l2e: L2EConfig = field(default_factory=L2EConfig)
    rnd: RNDConfig = field(default_factory=RNDConfig)
    icm: ICMConfig = field(default_factory=ICMConfig)
    apt: APTConfig = field(default_factory=APTConfig)
    shaping: ShapingConfig = field(default_factory=ShapingConfig)
    # keyword arguments of gym.make (--set env_kwargs.healthy_reward=0): part of what the run
    # computes, checked against the environment's signature (envs.check_env_kwargs)
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    rng: str = setting(
        RNG_SCHEME,
        "How the run draws its random numbers: one stream per purpose (streams.py), so that the "
        "arms of a seed share them.",
        choices=(RNG_SCHEME,),
    )


# the sections of RunConfig (one per learner, and the shaping), read from it, not kept by hand
SECTIONS = tuple(
    f.name
    for f in dataclasses.fields(RunConfig)
    if f.default_factory is not dataclasses.MISSING and dataclasses.is_dataclass(f.default_factory)
)
ENV_KWARGS = "env_kwargs"  # --set env_kwargs.<name>=<TOML literal>
# the run's identity: its own options and its run directory's name, never --set; and what
# the code decides (rng)
IDENTITY = ("task", "env_id", "algo", "safety", "seed", "profile", "rng")
# what a resumed run may change: how it runs, not what it computes
MAY_CHANGE_ON_RESUME = ("threads", "device", "checkpoint_every", "phases")

# Profiles: named budgets, each in one place: the settings it gives a run (keys as for --set),
# the demonstrations its grids record, and what `safex reproduce` runs with it.
PAPER_ALGOS = ("sac", "proto", "l2e")  # the paper's three, whatever else is registered
PAPER_TASKS = tuple(name for name, spec in TASKS.items() if spec.paper)


@dataclass(frozen=True)
class Profile:
    settings: dict[str, Any]
    demo_episodes: int  # demonstrations a grid records for a task
    demonstrator_steps: int  # environment steps their SAC demonstrator trains for
    tasks: tuple[str, ...]  # what `safex reproduce --profile <name>` runs: tasks x algos x
    algos: tuple[str, ...]  # seeds, with and without the safety model
    seeds: tuple[int, ...]
    demos: str | None = None  # the profile whose demonstrations it shares (None: its own)


MEDIUM = {
    "episodes_per_phase": 100,
    "warmup_steps": 300,
    "buffer_size": 100_000,
    "batch_size": 256,
    "checkpoint_every": 20,
    "pretrain_epochs": 1000,
    "val_every": 100,
}


PAPER = {
    "episodes_per_phase": 2500,
    "warmup_steps": 5000,
    "buffer_size": 1_000_000,
    "batch_size": 256,
    "checkpoint_every": 100,
    "compile": True,
    "pretrain_epochs": 1000,
    "val_every": 100,
}

PROFILES: dict[str, Profile] = {
    "paper": Profile(PAPER, 100, 20_000, PAPER_TASKS, PAPER_ALGOS, (0, 1, 2, 3, 4)),
    # the paper's exploration phase alone, which its claim (Exp. Length) is about: its settings,
    # demonstrations and seeds; a run continues into its task phase with --set phases=both
    "paper-explore": Profile(
        {**PAPER, "phases": "explore"},
        100,
        20_000,
        PAPER_TASKS,
        PAPER_ALGOS,
        (0, 1, 2, 3, 4),
        demos="paper",
    ),
    # sized on 2 cores: the most seeds of SAC with and without safety in 100 minutes (docs/grids.md)
    "medium": Profile(
        MEDIUM,
        100,
        5000,
        ("hopper", "walker2d"),
        ("sac",),
        (0, 1, 2, 3, 4),
    ),
    # the paper's whole Table 1 (its three algorithms on its four tasks) at the medium scale
    "medium-table1": Profile(MEDIUM, 100, 5000, PAPER_TASKS, PAPER_ALGOS, (0, 1, 2, 3, 4)),
    # the whole pipeline within 8 minutes on the slowest 2-core machine (docs/grids.md)
    "quick": Profile(
        {
            "episodes_per_phase": 20,
            "warmup_steps": 100,
            "buffer_size": 100_000,
            "batch_size": 256,
            "checkpoint_every": 20,
            "pretrain_epochs": 200,
            "val_every": 20,
        },
        20,
        3000,
        ("hopper",),
        PAPER_ALGOS,
        (0, 1),
    ),
    "smoke": Profile(
        {
            "episodes_per_phase": 3,
            "warmup_steps": 64,
            "buffer_size": 10_000,
            "batch_size": 32,
            "checkpoint_every": 2,
            "pretrain_epochs": 10,
            "val_every": 5,
        },
        12,
        300,
        ("hopper",),
        PAPER_ALGOS,
        (0,),
    ),
}


# --- the settings as a flat list of keys ---------------------------------------------------


@dataclass(frozen=True)
class Setting:
    key: str  # "warmup_steps" or "sac.lr"
    type: Any
    default: Any
    help: str
    bounds: dict


def _fields(cls: type, prefix: str = "") -> list[Setting]:
    hints = typing.get_type_hints(cls)
    out: list[Setting] = []
    for f in dataclasses.fields(cls):
        if f.name == ENV_KWARGS:  # a free table, not a setting of its own
            continue
        if f.name in SECTIONS and not prefix:
            out += _fields(hints[f.name], f"{f.name}.")
            continue
        bounds = {k: v for k, v in f.metadata.items() if k != "help"}
        out.append(Setting(prefix + f.name, hints[f.name], f.default, f.metadata["help"], bounds))
    return out


SETTINGS: dict[str, Setting] = {s.key: s for s in _fields(RunConfig)}


def settable() -> list[Setting]:
    """Every setting ``--set`` accepts, in the order of the dataclasses."""
    return [s for s in SETTINGS.values() if s.key not in IDENTITY]


def default_of(key: str, profile: str | None = None) -> Any:
    """The default of a setting, in ``profile`` if it sets it (for help texts: never a copy)."""
    if profile is not None and key in PROFILES[profile].settings:
        return PROFILES[profile].settings[key]
    return SETTINGS[key].default


def get(cfg: RunConfig, key: str) -> Any:
    section, _, name = key.rpartition(".")
    return getattr(getattr(cfg, section) if section else cfg, name)


def flatten(values: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"sac": {"lr": 1e-3}}`` (a TOML table) -> ``{"sac.lr": 1e-3}``."""
    out: dict[str, Any] = {}
    for k, v in values.items():
        if isinstance(v, dict):
            out.update(flatten(v, f"{prefix}{k}."))
        else:
            out[prefix + k] = v
    return out


def parse_assignments(items: list[str], option: str = "--set") -> dict[str, str]:
    """``["sac.lr=1e-3", ...]`` (repeated ``--set``) -> ``{"sac.lr": "1e-3"}``."""
    out: dict[str, str] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            example = "sac.lr=1e-3" if option == "--set" else "healthy_reward=0"
            raise SafexError(f"{option} takes KEY=VALUE (e.g. {example}), not '{item}'.")
        out[key.strip()] = value.strip()
    return out


def _convert(s: Setting, value: Any, source: str) -> Any:
    """A value from the command line (text) or a TOML/JSON file (typed), as the setting's type."""
    kinds = typing.get_args(s.type) if isinstance(s.type, types.UnionType) else (s.type,)
    optional = type(None) in kinds
    kind = next(k for k in kinds if k is not type(None))
    bad = SafexError(f"{s.key} ({source}) must be {_describe(s)}, not {value!r}.")
    if isinstance(value, str) and kind is not str:
        text = value.strip().lower()
        if optional and text in ("none", "null"):
            return None
        if kind is bool:
            if text not in ("true", "false", "1", "0", "yes", "no"):
                raise bad
            return text in ("true", "1", "yes")
        try:
            value = kind(text)
        except ValueError:
            raise bad from None
    if value is None and optional:
        return None
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if type(value) is not kind or (kind is float and not math.isfinite(value)):
        raise bad
    return value


def _describe(s: Setting) -> str:
    kinds = typing.get_args(s.type) if isinstance(s.type, types.UnionType) else (s.type,)
    kind = next(k for k in kinds if k is not type(None))
    words = {int: "an integer", float: "a finite number", bool: "true or false", str: "a name"}
    text = words[kind]
    b = s.bounds
    if "choices" in b:
        text = "one of " + ", ".join(b["choices"])
    parts = [f">= {b['min']}" if "min" in b else "", f"> {b['gt']}" if "gt" in b else ""]
    parts += [f"<= {b['max']}" if "max" in b else "", f"< {b['lt']}" if "lt" in b else ""]
    return " ".join([text, " and ".join(p for p in parts if p)]).strip()


def apply_settings(cfg: RunConfig, values: dict[str, Any], source: str = "--set") -> RunConfig:
    """``cfg`` with ``values`` (keys as for ``--set``) on top; an unknown key, a run's identity
    or a value of the wrong type is refused in one sentence naming it and ``source``."""
    sections = {name: {} for name in SECTIONS}
    top: dict[str, Any] = {}
    env_kwargs = dict(cfg.env_kwargs)
    for key, value in values.items():
        if key.startswith(ENV_KWARGS + "."):
            env_kwargs[key.split(".", 1)[1]] = _literal(value, key, source)
            continue
        if key in IDENTITY:
            raise SafexError(f"{key} ({source}) is part of the run's identity: use its own option.")
        if key not in SETTINGS or key in SECTIONS:
            known = [k for k in SETTINGS if k not in SECTIONS and k not in IDENTITY]
            raise SafexError(
                f"Unknown setting '{key}' in {source}{did_you_mean(key, known)}: "
                "'safex settings' lists every setting."
            )
        section, _, name = key.rpartition(".")
        (sections[section] if section else top)[name] = _convert(SETTINGS[key], value, source)
    changes = {
        name: dataclasses.replace(getattr(cfg, name), **kw) for name, kw in sections.items() if kw
    }
    return dataclasses.replace(cfg, **top, **changes, env_kwargs=env_kwargs)


def env_kwargs_of(items: list[str], source: str) -> dict[str, Any]:
    """``["healthy_reward=0"]`` -> ``{"healthy_reward": 0}`` (values as TOML literals)."""
    return {
        key: _literal(value, f"{ENV_KWARGS}.{key}", source)
        for key, value in parse_assignments(items, source).items()
    }


def _literal(value: Any, key: str, source: str) -> Any:
    """An environment argument: a TOML value as it is, a command line's text read as a TOML
    literal (``0``, ``1.5``, ``true``, ``"text"``, ``[0.2, 1.0]``)."""
    if not isinstance(value, str):
        return value
    import tomllib

    try:
        return tomllib.loads(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError:
        text = value.strip()
        hint = (
            f" (a tuple is written as a list: {key}=[{text[1:-1].replace(',', ', ')}])"
            if text.startswith("(") and text.endswith(")")
            else ""
        )
        raise SafexError(
            f'{key} ({source}) must be a TOML literal (0, 1.5, true, "text", [1, 2]), not '
            f"{value!r}{hint}."
        ) from None


def check_config(cfg: RunConfig) -> None:
    """Refuse, before any work, a setting no run can have (from a profile, a grid or a flag)."""
    for s in SETTINGS.values():
        value = get(cfg, s.key)
        if value is None:
            continue
        b = s.bounds
        if "choices" in b and value not in b["choices"]:
            raise SafexError(
                f"Unknown {s.key} '{value}'{did_you_mean(str(value), b['choices'])}: use one of "
                f"{', '.join(b['choices'])}."
            )
        value = _convert(s, value, "config")
        ok = ("min" not in b or value >= b["min"]) and ("max" not in b or value <= b["max"])
        ok = ok and ("gt" not in b or value > b["gt"]) and ("lt" not in b or value < b["lt"])
        if not ok:
            name = s.key if "." in s.key else "--" + s.key.replace("_", "-")
            raise SafexError(f"{name} must be {_describe(s)}, not {value}.")
    if cfg.buffer_size < cfg.batch_size:
        raise SafexError(
            f"--buffer-size {cfg.buffer_size} is smaller than a batch (--batch-size "
            f"{cfg.batch_size})."
        )
    if cfg.device == "cuda" and not _cuda():
        raise SafexError("--device cuda was asked for, but this machine has no CUDA device.")


def make_config(
    task: str,
    algo: str = "sac",
    safety: bool = False,
    seed: int = 0,
    profile: str = "paper",
    settings: dict[str, Any] | None = None,
    settings_source: str = "--set",
    **overrides: Any,
) -> RunConfig:
    """A run configuration: the defaults, the profile's values, then ``settings`` (``--set``,
    named ``settings_source`` in errors), then explicit options (not None) on top."""
    if algo not in REGISTRY:
        raise unknown("algorithm", algo, REGISTRY)
    if profile not in PROFILES:
        raise unknown("profile", profile, PROFILES)
    from safex_cli.envs import resolve_task

    t = resolve_task(task)
    cfg = RunConfig(task=t.name, env_id=t.env_id, algo=algo, safety=safety, seed=seed)
    cfg = dataclasses.replace(cfg, profile=profile)
    cfg = apply_settings(cfg, PROFILES[profile].settings, f"profile {profile}")
    cfg = apply_settings(cfg, settings or {}, settings_source)
    cfg = apply_settings(cfg, {k: v for k, v in overrides.items() if v is not None}, "options")
    check_config(cfg)
    if cfg.env_kwargs:
        from safex_cli.envs import check_env_kwargs

        check_env_kwargs(cfg.env_id, cfg.env_kwargs, settings_source)
    return cfg


def demonstrator_config(
    task: str,
    steps: int,
    seed: int,
    env_kwargs: dict[str, Any] | None = None,
    threads: int = DEFAULT_THREADS,
    settings: dict[str, Any] | None = None,
) -> RunConfig:
    """The SAC demonstrator's run: the paper profile's settings and ``settings`` (``--set``),
    ``steps`` environment steps with a fifth of them (at most 5000) uniform warm-up, eager."""
    from safex_cli.envs import resolve_task

    return make_config(
        resolve_task(task).name,  # a Gymnasium id: its short name where it has one
        "sac",
        seed=seed,
        profile="paper",
        settings={
            **(settings or {}),
            **{f"env_kwargs.{k}": v for k, v in (env_kwargs or {}).items()},
        },
        max_env_steps=steps,
        warmup_steps=min(5000, steps // 5),
        compile=False,
        threads=threads,
    )


def config_from_dict(data: dict[str, Any]) -> RunConfig:
    """A configuration read back from ``config.json`` (a file of an older safex, without the
    sections, gets their defaults)."""
    names = {f.name for f in dataclasses.fields(RunConfig)}
    values = {k: v for k, v in data.items() if k in names and k not in SECTIONS}
    values.setdefault("rng", "global")  # before streams.py: one global generator for all
    cfg = RunConfig(**values)
    sections = {}
    for name in SECTIONS:
        section = getattr(cfg, name)
        known = {f.name for f in dataclasses.fields(section)}
        given = {k: v for k, v in (data.get(name) or {}).items() if k in known}
        sections[name] = dataclasses.replace(section, **given)
    return dataclasses.replace(cfg, **sections)


def changed_settings(saved: RunConfig, given: RunConfig) -> list[tuple[str, Any, Any]]:
    """(key, saved, given) of each setting that differs and may not change on resume."""
    a, b = flatten(asdict(saved)), flatten(asdict(given))
    changed = [
        (k, a[k], b[k]) for k in SETTINGS if k not in MAY_CHANGE_ON_RESUME and a.get(k) != b.get(k)
    ]
    if saved.env_kwargs != given.env_kwargs:
        changed.append((ENV_KWARGS, saved.env_kwargs, given.env_kwargs))
    return changed


def _cuda() -> bool:
    import torch

    return torch.cuda.is_available()


def profile_table() -> str:
    """The profiles' budgets as docs/usage.md shows them (a test keeps the two the same)."""
    rows = [
        "| profile | episodes per phase | phases | warm-up steps | buffer | batch | compiled |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, profile in PROFILES.items():
        v = {**asdict(RunConfig()), **profile.settings}
        rows.append(
            f"| `{name}` | {v['episodes_per_phase']} | {v['phases']} | {v['warmup_steps']} | "
            f"{v['buffer_size']:,} | {v['batch_size']} | {'yes' if v['compile'] else 'no'} |"
        )
    return "\n".join(rows) + "\n"
