"""The algorithm registry: one entry per learner, in the order the report shows them.

An entry names the exploration module (a reward plugged into the SAC update, ``agents/base.py``;
None for plain SAC), the label of its Table 1 row ("+Ours" is added for the safety variant) and
its colour in the figures. A new method is one file under ``agents/`` and one entry here (and,
if it has settings, its section in ``config.RunConfig``).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from safex_cli.agents.base import RewardModule
    from safex_cli.config import RunConfig

ModuleFactory = Callable[["RunConfig", int, int], "RewardModule"]


@dataclass(frozen=True)
class Algorithm:
    name: str
    label: str
    colour: str
    module: ModuleFactory | None = None  # (config, obs_dim, act_dim) -> reward module


def _proto(cfg: RunConfig, obs_dim: int, act_dim: int) -> Any:
    from safex_cli.agents.proto import Proto
    from safex_cli.agents.reference import ReferenceProto

    twin = ReferenceProto if cfg.impl == "reference" else Proto
    return twin(obs_dim, **asdict(cfg.proto))


def _l2e(cfg: RunConfig, obs_dim: int, act_dim: int) -> Any:
    from safex_cli.agents.l2e import Disagreement
    from safex_cli.agents.reference import ReferenceDisagreement

    twin = ReferenceDisagreement if cfg.impl == "reference" else Disagreement
    return twin(obs_dim, act_dim, **asdict(cfg.l2e))


def _rnd(cfg: RunConfig, obs_dim: int, act_dim: int) -> Any:
    from safex_cli.agents.rnd import RND

    return RND(obs_dim, **asdict(cfg.rnd))


REGISTRY: dict[str, Algorithm] = {
    a.name: a
    for a in (
        Algorithm("sac", "SAC", "C0"),
        Algorithm("proto", "Proto", "C1", _proto),
        Algorithm("l2e", "L2E", "C2", _l2e),
        Algorithm("rnd", "RND", "C4", _rnd),  # not in the paper: reproduce and grids leave it out
    )
}


def label(algo: str, safety: bool) -> str:
    """The Table 1 row of a run: "SAC", "SAC+Ours"; an unregistered name stands for itself."""
    base = REGISTRY[algo].label if algo in REGISTRY else algo
    return base + ("+Ours" if safety else "")


def colour(algo: str) -> str:
    return REGISTRY[algo].colour if algo in REGISTRY else "C3"


def rows(algos: Iterable[str]) -> list[tuple[str, bool, str]]:
    """(algo, safety, label) for each algorithm given, registry order first, both variants."""
    present = set(algos)
    order = [a for a in REGISTRY if a in present] + sorted(present - set(REGISTRY))
    return [(a, s, label(a, s)) for a in order for s in (False, True)]
