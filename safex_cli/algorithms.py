"""The algorithm registry: one entry per learner, in the order the report shows them.

An entry names the exploration module's factory in its plain file (a reward that learns before
the SAC update, ``agents/base.py``; None for plain SAC: a backend beneath a plain module is
picked by ``backends.pick``), the label of its Table 1 row ("+Ours" is added for the safety
variant) and its colour in the figures. A new method is one file under ``agents/`` and one entry
here (and, if it has settings, its section in ``config.RunConfig``).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass


@dataclass(frozen=True)
class Algorithm:
    name: str
    label: str
    colour: str
    # where the exploration module's factory is, "package.module:function", a function of
    # (run config, obs_dim, act_dim) -> reward module; None for plain SAC. Imported only when a
    # run builds it: reading the registry loads no learner (no torch, no import circle).
    module: str | None = None


REGISTRY: dict[str, Algorithm] = {
    a.name: a
    for a in (
        Algorithm("sac", "SAC", "C0"),
        Algorithm("proto", "Proto", "C1", "safex_cli.agents.proto:build"),
        Algorithm("l2e", "L2E", "C2", "safex_cli.agents.l2e:build"),
        # not in the paper: reproduce and grids leave it out
        Algorithm("rnd", "RND", "C4", "safex_cli.agents.rnd:build"),
        Algorithm("icm", "ICM", "C5", "safex_cli.agents.icm:build"),
        Algorithm("apt", "APT", "C6", "safex_cli.agents.apt:build"),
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
